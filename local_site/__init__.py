"""local_site package."""

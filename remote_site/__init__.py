"""remote_site package."""

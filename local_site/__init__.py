"""The local site: the operator's robot (see :mod:`local_site.site`)."""

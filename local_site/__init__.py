"""The local site: the operator's robot (see :mod:`telemap.local_site.site`)."""

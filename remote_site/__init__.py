"""The remote site: the robot in the remote workspace (see :mod:`telemap.remote_site.site`)."""

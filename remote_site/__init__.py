"""The remote site: the robot in the remote workspace (see :mod:`remote_site.site`)."""

"""The network link to a remote lab: the wire protocol, its keys (:mod:`.auth`), addresses, the
client site :class:`~.remote.UdpSite`, and the lab emulator (``vbcs lab``: :mod:`.labserver`,
:mod:`.labsession`, :mod:`.labrun`) with the lab's own limits (:mod:`.limits`)."""

"""The virtual lab: actuator models (paper Eq. 15, servo-hydraulic with control-structure
interaction), the specimen carriage, and :class:`~.local.LocalSite`, the site that runs them in
process. Its abstract bases (``ActuatorBank``, ``Specimen``, ``Plant``) are in :mod:`.local`."""

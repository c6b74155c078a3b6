"""Studies built on runs and hybrid tests: the paper's Tables 5 and 6 (:mod:`.tables`), what
control-structure interaction changes (:mod:`.csi_tables`), robustness over random draws of the
lab's parameters (:mod:`.perturb`)."""

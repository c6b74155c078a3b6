"""Studies built on runs and hybrid tests: the paper's Tables 5 and 6 (:mod:`.tables`), what
control-structure interaction changes (:mod:`.csi_tables`), robustness over random draws of the
lab's parameters (:mod:`.perturb`), the RTHS benchmark's own problem against its Table 3
(:mod:`.vrths`, :mod:`.vrths_frame`; its data in ``data/``)."""

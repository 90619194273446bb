"""Iterative learning from logged runs: ``postproc refine`` (issue 19).

    run the tables on the machine, log it (postproc.identify.log: run log with u_c)
      --align.align_run--> the log's motion found against the program's reference,
                           its u_c against the table it claims
      --learn.refine-->    measured model error d = P_meas − P_model(u_c applied),
                           zero-phase low-pass, learning gain γ
                           -> NMPFP again with the cost's target moved onto R
                           (compensate(target_offset_mm=...)), then one linear
                           step through the friction-free loop: new tables
      --guard-->           per axis, the old table where the next run is not predicted better

:mod:`postproc.refine.virtual` runs a table on the virtual CNC and logs it in the same
format (with timing jitter and a lead-in), for tests and ``benchmarks/refine.py``.
"""

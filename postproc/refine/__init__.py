"""Iterative learning from logged runs: ``postproc refine`` (issue 19).

    run the tables on the machine, log it (postproc.identify.log: run log with u_c)
      --align.align_run--> the log's motion found against the program's reference,
                           its u_c against the table it claims
      --learn.refine-->    the logged error R − P_meas, zero-phase low-pass, gain γ;
                           axes with long rests: one norm-optimal step on the table
                           through the friction-free loop (less freely at rests);
                           the others: NMPFP again with its target moved by what the
                           model missed (compensate(target_offset_mm=...)), then
                           that step: new tables
      --guard-->           per stretch of motion, the log's measured max against the best
                           run before (refine.history, <stem>.refine.npz): a worse stretch
                           goes half way back to the better table; per axis, the old table
                           where the next run is not predicted better

:mod:`postproc.refine.virtual` runs a table on the virtual CNC and logs it in the same
format (with timing jitter and a lead-in), for tests and ``benchmarks/refine.py``.
"""

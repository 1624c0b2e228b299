"""Application layer: scenarios (TOML), the single-run runner, Monte Carlo batches, reports.

The only part of ``ins_sim`` (with :mod:`ins_sim.cli` and :mod:`ins_sim.bench`) that knows
``trajectories`` and ``compensation`` as well as the base.
"""

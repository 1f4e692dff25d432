"""Running robots: the closed loop of an episode and everything around a run.

What it holds (one small module each): the command line shared by the examples
(:mod:`harness.cli`), the result folder, its lock, signals and atomic files
(:mod:`harness.results`), the time-series recorder (:mod:`harness.recorder`), command
sources and disturbances (:mod:`harness.commands`), per-robot gaits (:mod:`harness.gaits`),
fall criteria (:mod:`harness.falls`), metrics (:mod:`harness.metrics`), the episode loop
(:mod:`harness.episode`), the walk plot (:mod:`harness.plots`) and the batch runner, local
pool or Ray (:mod:`harness.batch`).

May import: ``robots``, ``planners``, ``wbc``, ``backends``, ``viz`` (never ``examples``).
The modules the examples need before their command line is checked (``cli``, ``results``,
``recorder``) import nothing heavy, and this package imports no module of its own on import,
so ``--help`` stays fast.
"""

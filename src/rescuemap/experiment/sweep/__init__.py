"""Sweeps: the experiment's work over a factorial of arenas, seeds, positions, noise and methods, on the engine.

* :mod:`.config` the factorial's axes (TOML); :mod:`.plan` its scenes, noise draws, variants and tasks;
* :mod:`.evaluation` the one evaluation of a task and which way each metric is better;
* :mod:`.work` the tasks: a scene's scan, its noisy readings, the truth, one variant's record;
* :mod:`.records` a task's record and the sweep's folder; :mod:`.run` the sweep on the engine, resumable,
  and its estimate;
* :mod:`.stats` bootstrap intervals and paired comparisons; :mod:`.report` ``sweep.md`` and ``sweep.html``.
"""

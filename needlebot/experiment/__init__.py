"""Experiments: a TOML definition -> identification -> tuned controllers -> runs -> report.

- :mod:`~needlebot.experiment.spec`: the file's schema and its cases.
- :mod:`~needlebot.experiment.assemble`: plant + context + controller + reference of one case.
- :mod:`~needlebot.experiment.result`: the typed result of a case.
- :mod:`~needlebot.experiment.modelstore`: identify or reuse (the one identification path).
- :mod:`~needlebot.experiment.pretune`: tuning a controller's declared search space.
- :mod:`~needlebot.experiment.preflight`: the whole experiment checked before any work.
- :mod:`~needlebot.experiment.run`: orchestration (lock, resume, workers).
- :mod:`~needlebot.experiment.report`, :mod:`~needlebot.experiment.paper`: the report; the
  one module that knows the paper.
- :mod:`~needlebot.experiment.video`: the video of selected cases.

Every case of an experiment sees the same noise realisation (the plant and loop are seeded from
the experiment's ``seed``), so the rows differ only by controller and delay, and a rerun
reproduces ``results.json`` exactly.
"""

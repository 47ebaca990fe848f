"""Tuning a controller's settings against the physics with Optuna (``needlebot tune``).

Data flows one way: a TOML tuning definition (:mod:`~needlebot.tuning.definition`) -> a search
space checked against the controller's declared capabilities (:mod:`~needlebot.tuning.space`)
-> trials, each running the protocol's cases (:mod:`~needlebot.tuning.protocol`, the only module
that knows the experiment layer) and aggregating a metric (:mod:`~needlebot.tuning.objective`)
-> a study in a journal file or an RDB (:mod:`~needlebot.tuning.storage`), run by N local
workers (:mod:`~needlebot.tuning.study`) -> best.toml, study.json and plots
(:mod:`~needlebot.tuning.outputs`). :func:`needlebot.tuning.tune.tune` is the whole run.
"""

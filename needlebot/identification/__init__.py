"""ARX identification of the four motor axes (paper §3.1 and §5.1, SPEC §3).

>>> from needlebot.identification import estimation as est, pipeline
>>> dr = est.determinant_ratio(u, y, max_order=5)    # DR(n), n = 1..max_order (eqs. 21-22)
>>> n = est.select_order(u, y, max_order=5)          # int
>>> m = est.fit_arx_kalman(u, y, na=2, nb=1)         # ARXModel, with .history (eqs. 23-27)
>>> m = est.fit_arx_least_squares(u, y, na=2, nb=1)  # ARXModel
>>> result = pipeline.identify_plant(Plant, pipeline.IdentificationParams())  # the procedure

The package itself exports only the model types (:mod:`.arx`: ARX models of the axes and their
state-space forms), which the controllers import without the identification machinery.
Modules: :mod:`.estimation` (order tests, estimators), :mod:`.validation` (fit %, residuals),
:mod:`.collect` (experiments on the plant), :mod:`.pipeline` (the procedure),
:mod:`.figures` (paper Figs. 6-7). Input signals are in :mod:`needlebot.identification.excitation`.
"""

from needlebot.identification.arx import AXIS_NAMES, ARXModel, PlantModel, StateSpace

__all__ = ["AXIS_NAMES", "ARXModel", "PlantModel", "StateSpace"]

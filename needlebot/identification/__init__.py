"""ARX identification of the four motor axes (paper §3.1 and §5.1, SPEC §3).

>>> from needlebot import identification as ident
>>> dr = ident.determinant_ratio(u, y, max_order=5)    # DR(n), n = 1..max_order (eqs. 21-22)
>>> n = ident.select_order(u, y, max_order=5)          # int
>>> m = ident.fit_arx_kalman(u, y, na=2, nb=1)         # ARXModel, with .history (eqs. 23-27)
>>> m = ident.fit_arx_least_squares(u, y, na=2, nb=1)  # ARXModel
>>> result = ident.identify_plant(Plant, ident.IdentificationParams())  # the whole procedure

Modules: :mod:`.estimation` (order tests, estimators), :mod:`.validation` (fit %, residuals),
:mod:`.collect` (experiments on the plant), :mod:`.pipeline` (the procedure),
:mod:`.figures` (paper Figs. 6-7). Input signals are in :mod:`needlebot.excitation`.
"""

from needlebot.arx import AXIS_NAMES, ARXModel, PlantModel, StateSpace
from needlebot.identification.collect import IdentificationData, collect
from needlebot.identification.estimation import (
    DR_GROWTH_THRESHOLD,
    KALMAN_P0,
    KALMAN_Q,
    PE_COND_LIMIT,
    DeterminantRatioTest,
    IdentificationDataError,
    InformationCriteria,
    check_data,
    determinant_ratio,
    determinant_ratio_test,
    fit_arx_kalman,
    fit_arx_least_squares,
    hankel_matrix,
    information_criteria,
    regressors,
    select_order,
)
from needlebot.identification.pipeline import (
    AxisIdentification,
    IdentificationParams,
    IdentificationResult,
    identify_axis,
    identify_plant,
    record,
)
from needlebot.identification.validation import (
    Validation,
    autocorrelation,
    fit_percent,
    validate,
)

__all__ = [
    "AXIS_NAMES",
    "ARXModel",
    "PlantModel",
    "StateSpace",
    "IdentificationData",
    "collect",
    "DR_GROWTH_THRESHOLD",
    "KALMAN_P0",
    "KALMAN_Q",
    "PE_COND_LIMIT",
    "DeterminantRatioTest",
    "IdentificationDataError",
    "InformationCriteria",
    "check_data",
    "determinant_ratio",
    "determinant_ratio_test",
    "fit_arx_kalman",
    "fit_arx_least_squares",
    "hankel_matrix",
    "information_criteria",
    "regressors",
    "select_order",
    "AxisIdentification",
    "IdentificationParams",
    "IdentificationResult",
    "identify_axis",
    "identify_plant",
    "record",
    "Validation",
    "autocorrelation",
    "fit_percent",
    "validate",
]

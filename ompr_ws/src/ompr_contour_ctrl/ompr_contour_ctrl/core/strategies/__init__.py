"""Contour control strategies behind one interface (docs/strategies.md).

    from ompr_contour_ctrl.core.strategies import Strategy, Parameter

`base`: the interface (Strategy, StrategyContext, ReferenceSample, Measurement, Command,
Parameter, StrategyError, StrategyFault); `registry`: the names and classes (built-ins,
baselines, the entry point group `ompr_contour_ctrl.strategies`); `paper`: pid, ccc,
ff_ccc, ff_ccc_ilc (Fig. 7); `variable_gain`: Koren and Lo's variable-gain cross-coupling;
`contour_vector`: Yeh and Hsu's contour error vector cross-coupling; `mpcc`: model
predictive contouring control.
"""

from .base import (Command, Measurement, Parameter, ReferenceSample, Strategy,  # noqa: F401
                   StrategyContext, StrategyError, StrategyFault)
from .registry import (ENTRY_POINT_GROUP, strategy_class, strategy_names,  # noqa: F401
                       validate_parameters)

"""The strict checks of configuration values, re-exported from their home
:mod:`vservo_gym.core.checks` (users import them from here)."""
from vservo_gym.core.checks import (  # noqa: F401  (the private helpers word other modules' messages)
    __all__,
    _got,
    _is_bool,
    _show,
    _suffix,
    boolean,
    choice,
    instance,
    integer,
    interval,
    put,
    real,
    real_array,
    real_pair,
    seed,
)

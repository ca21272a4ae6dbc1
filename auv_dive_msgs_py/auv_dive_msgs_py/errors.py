"""Errors that the user's edge (CLI, node parameters) turns into exit code 2."""


class BadInput(ValueError):
    """Invalid user input. The message is one line naming the bad value."""


def as_number(name: str, v, *, positive: bool = False, nonneg: bool = False,
              allow_inf: bool = False) -> float:
    """``v`` as a float, or BadInput naming ``name`` and the value.

    NaN is always rejected, infinities unless ``allow_inf``; booleans are not
    numbers here (a YAML ``true`` where a period was meant is a mistake).
    """
    import math

    if isinstance(v, bool):
        raise BadInput(f"{name} must be a number, got {v!r}")
    try:
        f = float(v)
    except (TypeError, ValueError):
        raise BadInput(f"{name} must be a number, got {v!r}") from None
    if math.isnan(f) or (math.isinf(f) and not allow_inf):
        raise BadInput(f"{name} must be finite, got {v!r}")
    if positive and f <= 0:
        raise BadInput(f"{name} must be > 0, got {v!r}")
    if nonneg and f < 0:
        raise BadInput(f"{name} must be >= 0, got {v!r}")
    return f

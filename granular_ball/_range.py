"""The range in which squared distances between rows stay finite and nonzero.

The kernels sum squared differences (in the rows' dtype, summed in float64), which overflow
beyond about 1e154 (float64) or 1e19 (float32) and underflow below about 1e-154 or 1e-19. A fit
on rows outside the safe range works on the rows times a power of two, which is exact: every
rule of the split, the merges and Eq. 16 is unchanged by it, so the labels are those of the
rows at any scale inside the range.
"""

import math

import numpy as np

# log2 of the largest |x| (before the sqrt(d) margin) and of the smallest max |x| kept as is
_HIGH_EXP = {np.dtype(np.float64): 400, np.dtype(np.float32): 60}
_LOW_EXP = {np.dtype(np.float64): -400, np.dtype(np.float32): -50}


def _high_exp(dtype, width):
    """log2 of the largest |x| of ``width`` columns of ``dtype`` kept as is."""
    return _HIGH_EXP[np.dtype(dtype)] - math.ceil(0.5 * math.log2(max(width, 1)))


def _top(X):
    """max |x| without a temporary of X's size."""
    return max(float(X.max()), -float(X.min()))


def safe_exponent(X):
    """The k such that X * 2**k lies in the safe range: 0 for rows already inside it."""
    if X.size == 0:
        return 0
    top = _top(X)
    if top == 0.0:
        return 0
    exp = math.frexp(top)[1]            # top = f 2**exp, 0.5 <= f < 1
    high = _high_exp(X.dtype, X.shape[1])
    if exp > high:
        return high - exp
    if exp < _LOW_EXP[X.dtype]:
        return -exp
    return 0


def scaled(X, exponent, what="X", dtype=None):
    """Rows in a model's units, X * 2**exponent (exact, in X's dtype); a ValueError if they fall
    beyond the safe range of ``dtype`` (default X's), where their squared distances would
    overflow. Queries pass float64: their distances to the balls are taken in float64."""
    if exponent != 0:
        X = np.ldexp(X, exponent).astype(X.dtype, copy=False)
    high = _high_exp(dtype or X.dtype, X.shape[1])
    if X.size and math.frexp(_top(X))[1] > high + 1:
        limit = math.ldexp(1.0, high + 1 - exponent)
        raise ValueError(f"{what} holds values beyond +-{limit:.3g}: their squared distances to "
                         "the fitted balls overflow; fit on data of that scale")
    return X

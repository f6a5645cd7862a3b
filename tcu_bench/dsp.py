"""The few digital filters the KPIs need, in numpy (``scipy.signal`` costs ≈ 0.3–2 s to import).

Same definitions and conventions as ``scipy.signal`` (``butter`` low-pass via the bilinear
transform with pre-warping, ``bilinear`` of a transfer function, ``lfilter`` in direct form II
transposed, ``lfilter_zi``, ``filtfilt`` with odd padding); ``tests/test_kpis.py`` checks them
against SciPy to 1e-12. 1-D signals only.
"""

from __future__ import annotations

import numpy as np

__all__ = ["bilinear", "butter_lowpass", "filtfilt", "lfilter", "lfilter_zi"]


def _normalize(b: np.ndarray, a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    a = np.trim_zeros(np.atleast_1d(np.asarray(a, dtype=float)), "f")
    if a.size == 0:
        raise ValueError("the denominator has no nonzero coefficient")
    b = np.atleast_1d(np.asarray(b, dtype=float))
    return b / a[0], a / a[0]


def butter_lowpass(order: int, cutoff_hz: float, fs_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """Digital Butterworth low-pass ``(b, a)`` (``scipy.signal.butter(order, cutoff, fs=fs)``).

    Parameters
    ----------
    order : int
        Filter order (≥ 1).
    cutoff_hz : float
        −3 dB frequency (Hz), ``0 < cutoff < fs/2``.
    fs_hz : float
        Sample rate (Hz).

    Returns
    -------
    b, a : numpy.ndarray
        Numerator and denominator, ``a[0] = 1``.
    """
    if order < 1 or int(order) != order:
        raise ValueError(f"order must be a positive integer, got {order}")
    if not 0.0 < cutoff_hz < fs_hz / 2.0:
        raise ValueError(f"cutoff {cutoff_hz} Hz must be in (0, fs/2 = {fs_hz / 2.0}) Hz")
    n = int(order)
    m = np.arange(-n + 1, n, 2, dtype=float)
    p = -np.exp(1j * np.pi * m / (2 * n))  # analog prototype poles, cutoff 1 rad/s
    fs2 = 4.0  # bilinear at a normalised rate of 2 (Nyquist = 1)
    warped = fs2 * float(np.tan(np.pi * (2.0 * cutoff_hz / fs_hz) / 2.0))
    p = warped * p
    k = warped**n
    pz = (fs2 + p) / (fs2 - p)
    kz = k * np.real(1.0 / np.prod(fs2 - p))
    b = kz * np.real(np.poly(-np.ones(n)))
    a = np.real(np.poly(pz))
    return b, a


def bilinear(num: np.ndarray, den: np.ndarray, fs_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """Bilinear transform ``s = 2 fs (z − 1)/(z + 1)`` of an analog ``num(s)/den(s)``
    (``scipy.signal.bilinear``); returns normalised ``(b, a)`` in powers of ``z⁻¹``."""
    b = np.trim_zeros(np.atleast_1d(np.asarray(num, dtype=float)), "f")
    a = np.trim_zeros(np.atleast_1d(np.asarray(den, dtype=float)), "f")
    # 2 fs split between (z + 1) and (z − 1) against overflow, as SciPy does (same rounding)
    fac = np.sqrt(fs_hz * 2)
    zp1 = np.polynomial.Polynomial((+1, 1)) / fac
    zm1 = np.polynomial.Polynomial((-1, 1)) * fac
    n = max(len(a), len(b)) - 1
    numerator = sum(b_ * zp1 ** (n - q) * zm1**q for q, b_ in enumerate(b[::-1]))
    denominator = sum(a_ * zp1 ** (n - q) * zm1**q for q, a_ in enumerate(a[::-1]))
    return _normalize(numerator.coef[::-1].copy(), denominator.coef[::-1].copy())


def lfilter_zi(b: np.ndarray, a: np.ndarray) -> np.ndarray:
    """Initial state of :func:`lfilter` for the steady state of a unit step (``scipy.signal.lfilter_zi``)."""
    b, a = _normalize(b, a)
    n = max(len(a), len(b))
    a = np.concatenate([a, np.zeros(n - len(a))])
    b = np.concatenate([b, np.zeros(n - len(b))])
    if n == 1:
        return np.zeros(0)
    companion = np.zeros((n - 1, n - 1))
    companion[0, :] = -a[1:]
    companion[np.arange(1, n - 1), np.arange(0, n - 2)] = 1.0
    return np.linalg.solve(np.eye(n - 1) - companion.T, b[1:] - a[1:] * b[0])


def lfilter(b: np.ndarray, a: np.ndarray, x: np.ndarray,
            zi: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """IIR filter, direct form II transposed (``scipy.signal.lfilter``, 1-D).

    Returns
    -------
    y, zf : numpy.ndarray
        Output and final state (``zf`` is zeros-based when ``zi`` is None).
    """
    b, a = _normalize(b, a)
    n = max(len(a), len(b))
    bl = [float(v) for v in np.concatenate([b, np.zeros(n - len(b))])]
    al = [float(v) for v in np.concatenate([a, np.zeros(n - len(a))])]
    z = [0.0] * (n - 1) if zi is None else [float(v) for v in np.asarray(zi, dtype=float).ravel()]
    if len(z) != n - 1:
        raise ValueError(f"zi needs {n - 1} values, got {len(z)}")
    xs = np.asarray(x, dtype=float).tolist()
    y = [0.0] * len(xs)
    b0 = bl[0]
    rest = range(n - 2)
    for i, xn in enumerate(xs):
        yn = (z[0] + b0 * xn) if n > 1 else b0 * xn
        for k in rest:
            z[k] = z[k + 1] + xn * bl[k + 1] - yn * al[k + 1]
        if n > 1:
            z[n - 2] = xn * bl[n - 1] - yn * al[n - 1]
        y[i] = yn
    return np.array(y), np.array(z)


def filtfilt(b: np.ndarray, a: np.ndarray, x: np.ndarray, padlen: int | None = None) -> np.ndarray:
    """Zero-phase forward-backward filter with odd extension (``scipy.signal.filtfilt``, method
    ``"pad"``, padtype ``"odd"``; default ``padlen = 3 max(len(a), len(b))``)."""
    x = np.asarray(x, dtype=float)
    edge = 3 * max(len(a), len(b)) if padlen is None else int(padlen)
    if x.shape[0] <= edge:
        raise ValueError(f"the signal must be longer than padlen = {edge}")
    if edge > 0:
        ext = np.concatenate([2 * x[0] - x[edge:0:-1], x, 2 * x[-1] - x[-2:-(edge + 2):-1]])
    else:
        ext = x
    zi = lfilter_zi(b, a)
    y, _ = lfilter(b, a, ext, zi * ext[0])
    y, _ = lfilter(b, a, y[::-1], zi * y[-1])
    y = y[::-1]
    return y[edge:-edge] if edge > 0 else y

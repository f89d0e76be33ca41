"""Discrete (sampled) FOPID of Merrikh-Bayat et al., as Sousa & Barreto embed it in an 8-bit MCU.

Sousa & Barreto (S&B) section III-B, eqs. 16-22 and 29. With the modified Tustin map

    s = alpha (1 - z^-1)/(1 + z^-1),    alpha = w_c / tan(w_c T / 2)                (eqs. 16-17)

(exact at the crossover frequency w_c: alpha (1 - e^-jwT)/(1 + e^-jwT) = j w at w = w_c) and the power
series ((1 - x)/(1 + x))^a = sum_k f_k(a) x^k truncated after the memory M (eqs. 18-19), the controller
kp + ki s^-lam + kd s^mu (eq. 1, with s^-lam = s^-1 s^(1-lam)) becomes

    C(z) = K_p + K_i (1 + z^-1)/(1 - z^-1) sum_{k<=M} f_k(1 - lam) z^-k + K_d sum_{k<=M} f_k(mu) z^-k  (20)
    K_p = k_p,  K_i = k_i alpha^-lam,  K_d = k_d alpha^mu                                               (21)
         = (w_0 + w_1 z^-1 + ... + w_{M+1} z^-(M+1)) / (1 - z^-1)                                       (22)

and the incremental law u[k] = u[k-1] + sum_j w_j e[k-j] (eq. 29).

The coefficients come from a recurrence, for any M, not from hand-expanded formulas: g(x) = ((1-x)/(1+x))^a
satisfies (1 - x^2) g' = -2 a g, hence

    f_0 = 1,  f_1 = -2a,  (k + 1) f_{k+1} = -2a f_k + (k - 1) f_{k-1}.

Multiplying eq. 20 by (1 - z^-1): w_j = K_p (d_j0 - d_j1) + K_i (f_j + f_{j-1})(1 - lam)
+ K_d (f_j - f_{j-1})(mu), with f_{-1} = f_{M+1} = 0. For M = 5 this is eq. 28 except two misprints there
(w5's K_i bracket has -(2/3)(1-lam)^2, printed +; w6's K_i part enters with a minus, printed +):
tests/test_discrete.py shows where.

:class:`DiscreteFOPID` is the config's ``{type: discrete_fopid, ...}``: a *sampled* controller
(``sampled = True``), which :func:`fopidlab.sim.engine.simulate` runs in its sampled-data variant. It
models the MCU's limits of S&B Fig. 3: an A/D quantizer on the measurement (``adc_step``), the controller
arithmetic rounded to ``decimals`` decimals, and output saturation (``u_min``/``u_max``, clamped inside the
controller, so the stored u[k-1] is the clamped value: the velocity form then has no wind-up).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from fopidlab.errors import ConfigError
from fopidlab.models import controllers as _controllers
from fopidlab.models.controllers import Controller, FopidForm, ModeSet, stack_modes

__all__ = [
    "DiscreteFOPID",
    "tustin_alpha",
    "tustin_series",
    "w_coefficients",
    "incremental_law",
    "round_half_away",
]


def tustin_series(a: float | np.ndarray, M: int) -> np.ndarray:
    """f_0(a) ... f_M(a), the power-series coefficients of ((1 - x)/(1 + x))^a (S&B eq. 19), by recurrence.

    ``a`` may be an array (shape S): the result has shape (M + 1, *S).
    """
    a = np.asarray(a, dtype=float)
    if isinstance(M, bool) or not isinstance(M, (int, np.integer)) or M < 0:
        raise ValueError(f"M must be an integer >= 0, got {M!r}")
    f = np.zeros((M + 1, *a.shape))
    f[0] = 1.0
    if M >= 1:
        f[1] = -2.0 * a
    for k in range(1, M):
        f[k + 1] = (-2.0 * a * f[k] + (k - 1) * f[k - 1]) / (k + 1)
    return f


def tustin_alpha(T: float, wc: float | None) -> float:
    """Alpha = w_c / tan(w_c T / 2) (S&B eq. 17); ``wc=None`` is the plain Tustin limit 2 / T."""
    if wc is None:
        return 2.0 / T
    return wc / math.tan(wc * T / 2.0)


def w_coefficients(thetas: np.ndarray, T: float, M: int, wc: float | None) -> np.ndarray:
    """w_0 ... w_{M+1} of eq. 22 for each row (kp, ki, kd, lam, mu) of ``thetas``: shape (P, M + 2)."""
    th = np.atleast_2d(np.asarray(thetas, dtype=float))
    kp, ki, kd, lam, mu = (th[:, i] for i in range(5))
    alpha = tustin_alpha(T, wc)
    Kp, Ki, Kd = kp, ki * alpha ** (-lam), kd * alpha**mu  # eq. 21
    fi = np.zeros((M + 3, th.shape[0]))  # f_{-1} .. f_{M+1}, zero outside 0..M
    fd = np.zeros((M + 3, th.shape[0]))
    fi[1 : M + 2] = tustin_series(1.0 - lam, M)
    fd[1 : M + 2] = tustin_series(mu, M)
    w = Ki * (fi[1:] + fi[:-1]) + Kd * (fd[1:] - fd[:-1])  # (M + 2, P): j = 0 .. M + 1
    w[0] += Kp
    w[1] -= Kp
    return w.T.copy()


def round_half_away(x: np.ndarray | float, decimals: int | None) -> np.ndarray | float:
    """Round to ``decimals`` decimals, halves away from zero (C's ``round``); None leaves x unchanged."""
    if decimals is None:
        return x
    scale = 10.0**decimals
    return np.sign(x) * np.floor(np.abs(x) * scale + 0.5) / scale


def incremental_law(
    e: np.ndarray,
    w: np.ndarray,
    *,
    u_min: float | None = None,
    u_max: float | None = None,
    decimals: int | None = None,
) -> np.ndarray:
    """u[k] = u[k-1] + w^T E[k] (S&B eq. 29) on an error sequence, from rest (u[-1] = 0, e[<0] = 0).

    A plain-Python reference of what the simulation kernel and the exported C code do, step by step:
    u rounded to ``decimals`` (when given) and clamped to [u_min, u_max]; ``e`` and ``w`` are used as given
    (the caller rounds them).
    """
    e = np.asarray(e, dtype=float)
    w = np.asarray(w, dtype=float)
    lo = -np.inf if u_min is None else u_min
    hi = np.inf if u_max is None else u_max
    hist = np.zeros(w.size)
    out = np.empty(e.size)
    u = 0.0
    for k, ek in enumerate(e):
        hist[1:] = hist[:-1]
        hist[0] = ek
        u = float(round_half_away(u + float(w @ hist), decimals))
        u = min(max(u, lo), hi)
        out[k] = u
    return out


def _optional_number(obj: Any, name: str) -> None:
    value = getattr(obj, name)
    if value is None:
        return
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(f"controller.{name} must be a finite number or null, got {value!r}")
    setattr(obj, name, float(value))


@dataclass(kw_only=True)
class DiscreteFOPID(Controller):
    """Merrikh-Bayat's discrete FOPID (S&B eqs. 16-22, 29) with the MCU's limits (S&B Fig. 3).

    ``kp, ki, kd, lam, mu`` are the *continuous* gains and orders (S&B Comment 1), tuned as such; ``T`` is the
    sampling period [s], ``M`` the memory, ``wc`` the frequency [rad/s] where the modified Tustin map is exact
    (S&B use the loop's gain crossover; null = plain Tustin, alpha = 2/T). Optional MCU limits: ``u_min``,
    ``u_max`` (output clamp), ``adc_step`` (measurement quantizer, midtread), ``decimals`` (rounding of the
    coefficients, the error and the output).
    """

    kp: float = 0.0
    ki: float = 0.0
    kd: float = 0.0
    lam: float = 1.0
    mu: float = 1.0
    T: float
    M: int = 5
    wc: float | None = None
    u_min: float | None = None
    u_max: float | None = None
    adc_step: float | None = None
    decimals: int | None = None
    type_name: ClassVar[str] = "discrete_fopid"
    param_docs: ClassVar[dict[str, Any]] = {
        "kp": "proportional gain (continuous, S&B Comment 1)",
        "ki": "integral gain (continuous)",
        "kd": "derivative gain (continuous)",
        "lam": "integral order lambda, in [0, 2]",
        "mu": "derivative order mu, in [0, 2]",
        "T": "sampling period, s (> 0)",
        "M": "memory: samples of the fractional terms' expansion (>= 0)",
        "wc": "rad/s where the modified Tustin map is exact, in (0, pi/T); null: plain Tustin",
        "u_min": "lower clamp of the controller output (the MCU's); null: none",
        "u_max": "upper clamp of the controller output; null: none",
        "adc_step": "measurement quantizer step (midtread ADC); null: none",
        "decimals": "rounding of coefficients, error and output to this many decimals; null: none",
    }
    param_names: ClassVar[tuple[str, ...]] = ("kp", "ki", "kd", "lam", "mu")
    sampled: ClassVar[bool] = True
    realize_kind: ClassVar[str | None] = "incremental"

    def __post_init__(self) -> None:
        _controllers._check_numbers(self, ("kp", "ki", "kd", "lam", "mu", "T"))
        for name in ("lam", "mu"):
            if not 0.0 <= getattr(self, name) <= 2.0:
                raise ConfigError(f"controller.{name} must be in [0, 2], got {getattr(self, name)!r}")
        if self.T <= 0:
            raise ConfigError(f"controller.T must be > 0 (the sampling period in s), got {self.T!r}")
        if isinstance(self.M, bool) or not isinstance(self.M, int) or self.M < 0:
            raise ConfigError(f"controller.M must be an integer >= 0 (the memory), got {self.M!r}")
        for name in ("wc", "u_min", "u_max", "adc_step"):
            _optional_number(self, name)
        if self.wc is not None and not 0.0 < self.wc < math.pi / self.T:
            raise ConfigError(
                f"controller.wc must lie in (0, pi/T) = (0, {math.pi / self.T:.6g}) rad/s, got {self.wc!r}"
            )
        if self.u_min is not None and self.u_max is not None and not self.u_min < self.u_max:
            raise ConfigError(
                f"controller.u_min must be < controller.u_max, got {self.u_min} >= {self.u_max}"
            )
        if self.adc_step is not None and self.adc_step <= 0:
            raise ConfigError(
                f"controller.adc_step must be > 0 (or null: no quantizer), got {self.adc_step!r}"
            )
        d = self.decimals
        if d is not None and (isinstance(d, bool) or not isinstance(d, int) or not 0 <= d <= 15):
            raise ConfigError(f"controller.decimals must be an integer in [0, 15] or null, got {d!r}")

    # -- coefficients ------------------------------------------------------------------------------------
    @property
    def alpha(self) -> float:
        """Alpha of eq. 17."""
        return tustin_alpha(self.T, self.wc)

    def gains(self, theta: np.ndarray | None = None) -> dict[str, float]:
        """K_p, K_i, K_d of eq. 21 (S&B Comment 3: only used to compute the w)."""
        kp, ki, kd, lam, mu = (float(x) for x in (self.theta() if theta is None else theta)[:5])
        a = self.alpha
        return {"Kp": kp, "Ki": ki * a ** (-lam), "Kd": kd * a**mu}

    def coefficients(self, thetas: np.ndarray | None = None, *, rounded: bool = True) -> np.ndarray:
        """w_0 ... w_{M+1} (eq. 22) per row of ``thetas`` (P, M + 2), rounded to ``decimals`` as the MCU
        stores them unless ``rounded=False``. A 1-D ``thetas`` (None: this controller's) gives (M + 2,)."""
        th = self.theta() if thetas is None else np.asarray(thetas, dtype=float)
        w = w_coefficients(th, self.T, self.M, self.wc)
        if rounded:
            w = round_half_away(w, self.decimals)  # type: ignore[assignment]  # an array in, an array out
        return w[0] if th.ndim == 1 else w

    def _check_theta(self, thetas: np.ndarray) -> np.ndarray:
        th = np.atleast_2d(np.asarray(thetas, dtype=float))
        if th.shape[1] != 5:
            raise ConfigError(f"discrete_fopid needs 5 parameters (kp, ki, kd, lam, mu), got {th.shape[1]}")
        if np.any((th[:, 3:5] < 0) | (th[:, 3:5] > 2)):
            raise ConfigError("controller orders lam and mu must lie in [0, 2]")
        return th

    # -- frequency responses ------------------------------------------------------------------------------
    def freq_response(
        self, w: np.ndarray, theta: np.ndarray | None = None, *, rounded: bool = False
    ) -> np.ndarray:
        """C(z) at z = e^{j w T} (eq. 22), w in rad/s."""
        coef = self.coefficients(self.theta() if theta is None else theta, rounded=rounded)
        zinv = np.exp(-1j * np.asarray(w, dtype=float) * self.T)
        return np.polyval(coef[::-1], zinv) / (1.0 - zinv)

    def continuous_freq_response(self, w: np.ndarray, theta: np.ndarray | None = None) -> np.ndarray:
        """Kp + ki (jw)^-lam + kd (jw)^mu (S&B eq. 1), the controller the discrete one approximates."""
        kp, ki, kd, lam, mu = (float(x) for x in (self.theta() if theta is None else theta)[:5])
        s = 1j * np.asarray(w, dtype=float)
        return kp + ki * s ** (-lam) + kd * s**mu

    # -- Controller interface -------------------------------------------------------------------------------
    def frequency_response(self, w: np.ndarray, *, exact: bool = False) -> np.ndarray:
        """The z-domain response C(e^{jwT}) (eq. 22, unrounded coefficients) whatever ``exact``: it is what
        the sampled loop applies."""
        return self.freq_response(w)

    def fopid_form(self) -> FopidForm:
        """The continuous FOPID it approximates, kp + ki s^-lam + kd s^mu (S&B eq. 1): no filter."""
        return FopidForm(self.kp, self.ki, self.kd, self.lam, self.mu)

    def population_modes(self, thetas: np.ndarray) -> ModeSet:
        """A sampled controller has no continuous modal form: empty modes, after checking ``thetas``.

        (Config validation realizes every controller once; :func:`fopidlab.sim.engine.simulate` runs sampled
        controllers in its sampled-data variant, which uses :meth:`coefficients` instead.)"""
        th = self._check_theta(thetas)
        zeros = np.zeros(th.shape[0])
        return stack_modes([], zeros, zeros.copy())


_controllers.REGISTRY[DiscreteFOPID.type_name] = DiscreteFOPID

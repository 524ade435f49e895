"""The paths a robot can follow: explicit, implicit and parametric curves.

The paper gives the path "as a continuous function with continuous first
derivative", y = f(x) or F(x, y) = 0.  Each curve here is built from a Python
callable or from an expression string (:mod:`planner.expr`); callables may be
scalar-only (``math.sin``): they are vectorised automatically.  A curve carries
where the path starts and ends.

- :class:`ExplicitCurve`: y = f(x), x from ``x0`` to ``x_end`` (the paper's D is
  the sign of ``x_end - x0``).
- :class:`ParametricCurve`: (x(t), y(t)), t from ``t0`` to ``t1``.
- :class:`ImplicitCurve`: F(x, y) = 0 from a ``start`` point, travelled with an
  orientation, to an ``end`` point or for one lap of a closed curve.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from planner.errors import PlanError
from planner.expr import Expression

FloatArray = npt.NDArray[np.float64]
Fn1 = Callable[[FloatArray], FloatArray]
Fn2 = Callable[[FloatArray, FloatArray], FloatArray]
Orientation = Literal["ccw", "cw"]


def _finite(value: float, name: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise PlanError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(v):
        raise PlanError(f"{name} must be finite, got {v}")
    return v


def _span(a: float, b: float, name: str) -> None:
    """Refuse a range whose width is beyond float64 (its samples would be NaN)."""
    if not math.isfinite(b - a):
        raise PlanError(
            f"the range of {name} from {a:.6g} to {b:.6g} is wider than float64 can hold "
            f"(about 1.8e308); use a narrower one"
        )


def _vectorised(fn: Callable[..., Any], nargs: int, label: str) -> Callable[..., FloatArray]:
    """Wrap a user callable so that it maps arrays to float arrays.

    A callable that already works on arrays is used as it is; a scalar one
    (``math.sin``) goes through :func:`numpy.vectorize`.  A domain error at a
    point (``math.log(-1)``) makes that point NaN, which the planner reports
    with its place; any other exception becomes one :class:`PlanError`.
    """

    def scalar(*args: float) -> float:
        try:
            return float(fn(*args))
        except (ValueError, ArithmeticError):
            return math.nan
        except Exception as exc:
            raise PlanError(f"the curve {label} raised {type(exc).__name__}: {exc}") from None

    per_point = np.vectorize(scalar, otypes=[np.float64])
    probe = tuple(np.array([0.25, 0.5]) for _ in range(nargs))
    try:
        with np.errstate(all="ignore"):
            vector_ok = np.asarray(fn(*probe), dtype=np.float64).shape == (2,)
    except Exception:
        vector_ok = False

    def call(*args: FloatArray) -> FloatArray:
        with np.errstate(all="ignore"):
            if vector_ok:
                try:
                    result = np.asarray(fn(*args), dtype=np.float64)
                except (ValueError, ArithmeticError):
                    result = per_point(*args)
                except Exception as exc:
                    raise PlanError(
                        f"the curve {label} raised {type(exc).__name__}: {exc}"
                    ) from None
            else:
                result = per_point(*args)
        if result.shape != np.shape(args[0]):
            result = np.broadcast_to(result, np.shape(args[0])).astype(np.float64)
        return result

    return call


def _function(source: str | Callable[..., Any], variables: tuple[str, ...]) -> tuple[Any, str]:
    if isinstance(source, str):
        expr = Expression(source, variables)
        return expr, expr.text
    if callable(source):
        label = getattr(source, "__name__", type(source).__name__)
        return _vectorised(source, len(variables), label), label
    raise PlanError(f"a curve needs an expression or a callable, got {type(source).__name__}")


class Curve:
    """Base of the curves: a label for people and a dense sample for drawing."""

    label: str

    def sample(self, n: int = 2000) -> tuple[FloatArray, FloatArray]:
        """About ``n`` points along the path, in travel order (for drawing and distances)."""
        raise NotImplementedError

    def describe(self) -> dict[str, Any]:
        """What the curve is, as plain values (for recordings and logs)."""
        raise NotImplementedError


def _explain(fn: Any, *values: float) -> str:
    """Why an expression is not finite at a point ("" for a callable: it cannot say)."""
    return fn.explain(*values) if isinstance(fn, Expression) else ""


@dataclass(frozen=True)
class ParametricCurve(Curve):
    """The path (x(t), y(t)) for t from ``t0`` to ``t1`` (either order)."""

    fx: str | Callable[..., Any]
    fy: str | Callable[..., Any]
    t0: float
    t1: float
    label: str = ""
    _x: Fn1 = field(init=False, repr=False, compare=False)
    _y: Fn1 = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        fx, lx = _function(self.fx, ("t",))
        fy, ly = _function(self.fy, ("t",))
        object.__setattr__(self, "_x", fx)
        object.__setattr__(self, "_y", fy)
        object.__setattr__(self, "t0", _finite(self.t0, "t0"))
        object.__setattr__(self, "t1", _finite(self.t1, "t1"))
        _span(self.t0, self.t1, "t")
        if self.t0 == self.t1:
            raise PlanError(f"the parameter range is empty: t0 = t1 = {self.t0}")
        if not self.label:
            object.__setattr__(self, "label", f"x(t) = {lx}; y(t) = {ly}")

    def point(self, t: FloatArray) -> tuple[FloatArray, FloatArray]:
        return self._x(t), self._y(t)

    def explain(self, t: float) -> str:
        """Which sub-expression of x(t) or y(t) is not finite at t, and why."""
        why = _explain(self._x, t)
        return f"x(t): {why}" if why else (f"y(t): {w}" if (w := _explain(self._y, t)) else "")

    def sample(self, n: int = 2000) -> tuple[FloatArray, FloatArray]:
        return self.point(np.linspace(self.t0, self.t1, n))

    def describe(self) -> dict[str, Any]:
        return {"type": "parametric", "curve": self.label, "t0": self.t0, "t1": self.t1}


@dataclass(frozen=True)
class ExplicitCurve(Curve):
    """The path y = f(x), x from ``x0`` to ``x_end``.

    ``f`` is an expression in ``x`` (``"x**2"``) or a callable.
    """

    f: str | Callable[..., Any]
    x0: float
    x_end: float
    label: str = ""
    _f: Fn1 = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        fn, label = _function(self.f, ("x",))
        object.__setattr__(self, "_f", fn)
        object.__setattr__(self, "x0", _finite(self.x0, "the start x0"))
        object.__setattr__(self, "x_end", _finite(self.x_end, "the end x_end"))
        _span(self.x0, self.x_end, "x")
        if not self.label:
            object.__setattr__(self, "label", f"y = {label}")

    def y(self, x: FloatArray | float) -> FloatArray:
        return self._f(np.asarray(x, dtype=np.float64))

    def point(self, t: FloatArray) -> tuple[FloatArray, FloatArray]:
        return t, self._f(t)

    def explain(self, x: float) -> str:
        """Which sub-expression of f is not finite at x, and why."""
        return _explain(self._f, x)

    def sample(self, n: int = 2000) -> tuple[FloatArray, FloatArray]:
        xs = np.linspace(self.x0, self.x_end, n)
        return xs, self._f(xs)

    def describe(self) -> dict[str, Any]:
        return {"type": "explicit", "curve": self.label, "x0": self.x0, "x_end": self.x_end}


@dataclass(frozen=True)
class ImplicitCurve(Curve):
    """The path F(x, y) = 0, from ``start`` (projected onto the curve).

    ``orientation``: ``"ccw"`` travels along (-∂F/∂y, ∂F/∂x) — counterclockwise
    around a region where F < 0, such as the inside of ``x**2 + y**2 - 1`` —
    and ``"cw"`` the other way; None lets the planner's D choose (x increasing
    for D = 1).  The path ends at ``end`` (projected onto the curve) if given,
    else after ``laps`` laps of a closed curve; an open curve without ``end``
    is an error.
    """

    F: str | Callable[..., Any]
    start: tuple[float, float]
    end: tuple[float, float] | None = None
    orientation: Orientation | None = None
    laps: float = 1.0
    label: str = ""
    _F: Fn2 = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        fn, label = _function(self.F, ("x", "y"))
        object.__setattr__(self, "_F", fn)
        try:
            sx, sy = self.start
        except (TypeError, ValueError):
            raise PlanError(f"the start must be a point (x, y), got {self.start!r}") from None
        object.__setattr__(self, "start", (_finite(sx, "start x"), _finite(sy, "start y")))
        if self.end is not None:
            try:
                ex, ey = self.end
            except (TypeError, ValueError):
                raise PlanError(f"the end must be a point (x, y), got {self.end!r}") from None
            object.__setattr__(self, "end", (_finite(ex, "end x"), _finite(ey, "end y")))
        if self.orientation not in (None, "ccw", "cw"):
            raise PlanError(f"orientation must be 'ccw' or 'cw', got {self.orientation!r}")
        laps = _finite(self.laps, "laps")
        if laps <= 0:
            raise PlanError(f"laps must be > 0, got {laps}")
        if not self.label:
            object.__setattr__(self, "label", f"{label} = 0")

    def value(self, x: FloatArray, y: FloatArray) -> FloatArray:
        return self._F(x, y)

    def explain(self, x: float, y: float) -> str:
        """Which sub-expression of F is not finite at (x, y), and why."""
        return _explain(self._F, x, y)

    def sample(self, n: int = 2000) -> tuple[FloatArray, FloatArray]:
        from planner.trace import trace

        path = trace(self, spacing=None, n_hint=n)
        return path.x, path.y

    def describe(self) -> dict[str, Any]:
        return {
            "type": "implicit",
            "curve": self.label,
            "start": list(self.start),
            "end": None if self.end is None else list(self.end),
            "orientation": self.orientation,
            "laps": self.laps,
        }

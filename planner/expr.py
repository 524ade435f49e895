"""Curve expressions from strings, parsed without ``eval`` of arbitrary code.

Curves arrive as text from the command line and, later, over the network, so a
string is parsed with :mod:`ast` and every node is checked against a whitelist
before anything runs: numbers, the curve's variables (``x``, ``y`` or ``t``),
the constants ``pi``, ``e``, ``tau``, the operators ``+ - * / ** %`` and unary
``-``/``+``, and calls of the functions in :data:`FUNCTIONS`.  Names, attributes,
subscripts, comprehensions, lambdas, strings and keyword arguments are refused
with a :class:`~planner.errors.PlanError` that names the offending token.  Only
the checked tree is compiled, and it runs with no builtins, against numpy's
functions, so it evaluates a whole array of points at once.

Everything is float64: every number in the text becomes a ``numpy.float64``
before the tree is compiled, so no Python integer arithmetic ever runs
(``9**9**9`` is an overflow, found in microseconds, not a big integer computed
for ever).  A sub-expression without variables that is not finite (``1/0``,
``10**400``, ``(-8)**(1/3)``) is refused when the text is parsed;
:meth:`Expression.explain` names the sub-expression that first stops being
finite at a given point, for the planner's messages.
"""

from __future__ import annotations

import ast
import math
from collections.abc import Callable
from typing import Any, Final, cast

import numpy as np
import numpy.typing as npt

from planner.errors import PlanError

FloatArray = npt.NDArray[np.float64]

#: Functions an expression may call, with their numpy implementations.
FUNCTIONS: Final[dict[str, Callable[..., Any]]] = {
    "sin": np.sin,
    "cos": np.cos,
    "tan": np.tan,
    "asin": np.arcsin,
    "acos": np.arccos,
    "atan": np.arctan,
    "atan2": np.arctan2,
    "sinh": np.sinh,
    "cosh": np.cosh,
    "tanh": np.tanh,
    "exp": np.exp,
    "log": np.log,
    "log10": np.log10,
    "sqrt": np.sqrt,
    "cbrt": np.cbrt,
    "abs": np.abs,
    "hypot": np.hypot,
    "sign": np.sign,
    "min": np.minimum,
    "max": np.maximum,
}
CONSTANTS: Final[dict[str, np.float64]] = {
    "pi": np.float64(math.pi),
    "e": np.float64(math.e),
    "tau": np.float64(math.tau),
}
ARITY: Final[dict[str, int]] = {"atan2": 2, "hypot": 2, "min": 2, "max": 2}

_BINOPS: Final = {
    ast.Add: "+",
    ast.Sub: "-",
    ast.Mult: "*",
    ast.Div: "/",
    ast.Pow: "**",
    ast.Mod: "%",
}
_UNARY: Final = (ast.UAdd, ast.USub)
MAX_LENGTH: Final = 2000  # characters; a curve is a formula, not a program
MAX_DEPTH: Final = 60


def _describe(node: ast.AST) -> str:
    """A short text naming the token a person wrote."""
    try:
        return repr(ast.unparse(node))
    except Exception:
        return type(node).__name__


class Expression:
    """A checked expression in the variables ``variables``, evaluated with numpy in float64.

    >>> f = Expression("1/14*(x+4)*(x+1)*(x-1)*(x-3)+0.5", ("x",))
    >>> round(float(f(0.0)), 6)
    0.714286
    """

    def __init__(self, text: str, variables: tuple[str, ...]) -> None:
        if not isinstance(text, str):
            raise PlanError(f"a curve expression must be text, not {type(text).__name__}")
        self.text = text.strip()
        self.variables = variables
        if not self.text:
            raise PlanError("the curve expression is empty")
        if len(self.text) > MAX_LENGTH:
            raise PlanError(
                f"the curve expression is {len(self.text)} characters long; at most {MAX_LENGTH}"
            )
        try:
            tree = ast.parse(self.text, mode="eval")
        except SyntaxError as exc:
            where = f" at column {exc.offset}" if exc.offset else ""
            raise PlanError(
                f"cannot parse the curve expression {self.text!r}{where}: {exc.msg}"
            ) from None
        except (ValueError, RecursionError, MemoryError):
            raise PlanError(f"cannot parse the curve expression {self.text!r}") from None
        self._check(tree.body, depth=0)
        self.used = sorted({n.id for n in ast.walk(tree) if isinstance(n, ast.Name)})
        self._namespace: dict[str, Any] = {"__builtins__": {}, **FUNCTIONS, **CONSTANTS}
        self._tree = _Floats(self._namespace).visit(tree)
        ast.fix_missing_locations(self._tree)
        self._code = compile(self._tree, "<curve>", "eval")
        self._parts: list[tuple[ast.AST, Any, list[ast.expr]]] | None = None
        self._check_constants()

    def _check(self, node: ast.AST, depth: int) -> None:  # noqa: PLR0912  an AST whitelist: one branch per node kind, each refusal its own message
        if depth > MAX_DEPTH:
            raise PlanError(f"the curve expression {self.text!r} is nested too deeply")
        allowed = ", ".join(self.variables) or "no variables"
        if isinstance(node, ast.Constant):
            if isinstance(node.value, bool) or not isinstance(node.value, int | float):
                raise PlanError(
                    f"{_describe(node)} is not a number; curve expressions hold only numbers, "
                    f"the variables {allowed} and the functions {', '.join(FUNCTIONS)}"
                )
            try:
                value = float(node.value)
            except OverflowError:
                value = math.inf
            if not math.isfinite(value):
                shown = ast.get_source_segment(self.text, node) or repr(node.value)
                shown = shown if len(shown) <= 40 else shown[:20] + "..." + shown[-8:]
                raise PlanError(
                    f"the number {shown} in the curve expression is beyond float64 "
                    f"(about ±1.8e308); the planner computes in float64 only"
                )
            return
        if isinstance(node, ast.Name):
            if node.id not in self.variables and node.id not in CONSTANTS:
                hint = " (a function needs parentheses)" if node.id in FUNCTIONS else ""
                use = f"the variables {allowed} and " if self.variables else "numbers and "
                raise PlanError(
                    f"unknown name {node.id!r} in the expression {self.text!r}{hint}; "
                    f"use {use}the constants {', '.join(CONSTANTS)}"
                )
            return
        if isinstance(node, ast.BinOp):
            if type(node.op) not in _BINOPS:
                hint = "; use ** for powers" if isinstance(node.op, ast.BitXor) else ""
                raise PlanError(
                    f"operator {type(node.op).__name__} is not allowed in the curve expression "
                    f"{self.text!r}{hint}; allowed: {' '.join(_BINOPS.values())}"
                )
            self._check(node.left, depth + 1)
            self._check(node.right, depth + 1)
            return
        if isinstance(node, ast.UnaryOp):
            if not isinstance(node.op, _UNARY):
                raise PlanError(
                    f"operator {type(node.op).__name__} is not allowed in the curve expression "
                    f"{self.text!r}"
                )
            self._check(node.operand, depth + 1)
            return
        if isinstance(node, ast.Call):
            if not isinstance(node.func, ast.Name):
                raise PlanError(
                    f"{_describe(node.func)} cannot be called in a curve expression; "
                    f"call one of {', '.join(FUNCTIONS)}"
                )
            name = node.func.id
            if name not in FUNCTIONS:
                raise PlanError(
                    f"unknown function {name!r} in the curve expression {self.text!r}; "
                    f"allowed: {', '.join(FUNCTIONS)}"
                )
            if node.keywords or any(isinstance(a, ast.Starred) for a in node.args):
                raise PlanError(f"{name}() takes plain arguments only in a curve expression")
            arity = ARITY.get(name, 1)
            if len(node.args) != arity:
                raise PlanError(
                    f"{name}() takes {arity} argument{'s' if arity > 1 else ''}, "
                    f"got {len(node.args)} in the curve expression {self.text!r}"
                )
            for arg in node.args:
                self._check(arg, depth + 1)
            return
        if isinstance(node, ast.Attribute):
            raise PlanError(
                f"attribute access {_describe(node)} is not allowed in a curve expression"
            )
        raise PlanError(
            f"{_describe(node)} ({type(node).__name__}) is not allowed in a curve expression; "
            f"use numbers, {allowed}, + - * / ** % and the functions {', '.join(FUNCTIONS)}"
        )

    def _subexpressions(self) -> list[tuple[ast.AST, Any, list[ast.expr]]]:
        """Every operation of the tree, innermost first: (node, its code, its operands)."""
        if self._parts is None:
            parts: list[tuple[ast.AST, Any, list[ast.expr]]] = []

            def visit(node: ast.AST) -> None:
                operands = _operands(node)
                for child in operands:
                    visit(child)
                if operands:
                    code = compile(ast.Expression(body=cast(ast.expr, node)), "<curve>", "eval")
                    parts.append((node, code, operands))

            visit(self._tree.body)
            self._parts = parts
        return self._parts

    def _check_constants(self) -> None:
        """Refuse a sub-expression without variables that is not finite (``1/0``, ``9**9**9``)."""
        why = self.explain()
        if why:
            raise PlanError(f"the curve expression {self.text!r} cannot be computed: {why}")

    def explain(self, *values: float) -> str:
        """Which sub-expression first stops being finite at this point, and why ("" if none).

        ``values`` are the variables' values (none: only the sub-expressions
        without variables are looked at, and the answer holds for every point).
        """
        point = dict(zip(self.variables, values, strict=False))
        env = {k: np.float64(v) for k, v in point.items()}
        results: dict[int, float] = {}
        with np.errstate(all="ignore"):
            for node, code, operands in self._subexpressions():
                names = {n.id for n in ast.walk(node) if isinstance(n, ast.Name)}
                if any(n in self.variables and n not in point for n in names):
                    continue
                value = float(eval(code, self._namespace, env))
                results[id(node)] = value
                inputs = [self._value_of(o, results, env) for o in operands]
                if math.isfinite(value) or not all(math.isfinite(v) for v in inputs):
                    continue
                if point:
                    where = " at " + ", ".join(f"{k} = {v:.6g}" for k, v in point.items())
                else:
                    where = " for every " + (", ".join(self.variables) or "point")
                what, note = _cause(node, inputs, value)
                text = ast.get_source_segment(self.text, node) or ast.unparse(node)
                return f"{text!r} {what}{where}" + (f" ({note})" if note else "")
        return ""

    def _value_of(self, node: ast.AST, results: dict[int, float], env: dict[str, Any]) -> float:
        if id(node) in results:
            return results[id(node)]
        code = compile(ast.Expression(body=cast(ast.expr, node)), "<curve>", "eval")
        return float(eval(code, self._namespace, env))

    def __call__(self, *values: FloatArray | float) -> FloatArray:
        """Evaluate at the given points (arrays broadcast; numpy warnings silenced)."""
        env = {
            name: np.asarray(v, dtype=np.float64)
            for name, v in zip(self.variables, values, strict=True)
        }
        with np.errstate(all="ignore"):
            result = eval(self._code, self._namespace, env)
        out: FloatArray = np.asarray(result, dtype=np.float64)
        if out.shape != np.shape(values[0]):
            out = np.broadcast_to(out, np.shape(values[0])).astype(np.float64)
        return out

    def constant(self) -> float:
        """The value of an expression without variables (``2*pi``, ``-1/3``)."""
        if self.variables:
            raise PlanError(f"{self.text!r} has variables {self.variables}: not a constant")
        with np.errstate(all="ignore"):
            return float(eval(self._code, self._namespace, {}))

    def __repr__(self) -> str:
        return f"Expression({self.text!r}, {self.variables!r})"


class _Floats(ast.NodeTransformer):
    """Every number of the tree becomes a name bound to a ``numpy.float64``."""

    def __init__(self, namespace: dict[str, Any]) -> None:
        self.namespace = namespace
        self.count = 0

    def visit_Constant(self, node: ast.Constant) -> ast.AST:
        name = f"_k{self.count}"
        self.count += 1
        self.namespace[name] = np.float64(cast(float, node.value))
        return ast.copy_location(ast.Name(id=name, ctx=ast.Load()), node)


def _operands(node: ast.AST) -> list[ast.expr]:
    if isinstance(node, ast.BinOp):
        return [node.left, node.right]
    if isinstance(node, ast.UnaryOp):
        return [node.operand]
    if isinstance(node, ast.Call):
        return list(node.args)
    return []


def _cause(node: ast.AST, inputs: list[float], value: float) -> tuple[str, str]:
    """Why an operation on finite operands gave ``value`` (not finite): what, and a note."""
    complex_note = "the result would be complex; the planner computes in real float64 only"
    overflow = ("overflows float64", "beyond about ±1.8e308")
    if isinstance(node, ast.BinOp):
        a, b = inputs
        if isinstance(node.op, ast.Div) and b == 0:
            return "divides by zero", ""
        if isinstance(node.op, ast.Mod) and b == 0:
            return "takes a remainder modulo zero", ""
        if isinstance(node.op, ast.Pow):
            if a == 0 and b < 0:
                return "divides by zero", "0 to a negative power"
            if a < 0 and b != math.floor(b):
                return "is not a real number", "a negative number to a fractional power: " + (
                    complex_note
                )
        if math.isinf(value):
            return overflow
    if isinstance(node, ast.Call) and isinstance(node.func, ast.Name):
        name = node.func.id
        if name in ("log", "log10", "sqrt") and inputs[0] < 0:
            return "is not a real number", f"{name} of a negative number: {complex_note}"
        if name in ("log", "log10") and inputs[0] == 0:
            return "is infinite", f"{name} of zero"
        if name in ("asin", "acos") and abs(inputs[0]) > 1:
            return "is not a real number", f"{name} outside [-1, 1]: {complex_note}"
        if math.isinf(value):
            return overflow
    return ("is NaN (not a number)", "") if math.isnan(value) else ("is infinite", "")

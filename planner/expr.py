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
"""

from __future__ import annotations

import ast
import math
from collections.abc import Callable
from typing import Any, Final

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
CONSTANTS: Final[dict[str, float]] = {"pi": math.pi, "e": math.e, "tau": math.tau}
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
    """A checked expression in the variables ``variables``, evaluated with numpy.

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
        code = compile(tree, "<curve>", "eval")
        namespace: dict[str, Any] = {"__builtins__": {}, **FUNCTIONS, **CONSTANTS}
        self._code = code
        self._namespace = namespace

    def _check(self, node: ast.AST, depth: int) -> None:
        if depth > MAX_DEPTH:
            raise PlanError(f"the curve expression {self.text!r} is nested too deeply")
        allowed = ", ".join(self.variables)
        if isinstance(node, ast.Constant):
            if isinstance(node.value, bool) or not isinstance(node.value, int | float):
                raise PlanError(
                    f"{_describe(node)} is not a number; curve expressions hold only numbers, "
                    f"the variables {allowed} and the functions {', '.join(FUNCTIONS)}"
                )
            return
        if isinstance(node, ast.Name):
            if node.id not in self.variables and node.id not in CONSTANTS:
                hint = " (a function needs parentheses)" if node.id in FUNCTIONS else ""
                raise PlanError(
                    f"unknown name {node.id!r} in the curve expression {self.text!r}{hint}; "
                    f"use the variables {allowed} and the constants {', '.join(CONSTANTS)}"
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

    def __call__(self, *values: FloatArray | float) -> FloatArray:
        """Evaluate at the given points (arrays broadcast; numpy warnings silenced)."""
        env = dict(zip(self.variables, values, strict=True))
        with np.errstate(all="ignore"):
            result = eval(self._code, self._namespace, env)
        out: FloatArray = np.asarray(result, dtype=np.float64)
        if out.shape != np.shape(values[0]):
            out = np.broadcast_to(out, np.shape(values[0])).astype(np.float64)
        return out

    def __repr__(self) -> str:
        return f"Expression({self.text!r}, {self.variables!r})"

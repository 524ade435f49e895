"""Curve expressions as a person writes them, for titles: ``x**2 + y**2 - 1`` → ``x² + y² − 1``.

The expressions are typed in Python's syntax (:mod:`planner.expr`); a figure
shows them in the usual notation: integer powers as superscripts, ``·`` for a
product (nothing between a number and a symbol, or between two brackets),
``−`` for minus, ``π`` and ``τ``, ``√`` and ``|…|``.  Numbers are kept as they
were typed.  Text that is not an expression is left as it is.
"""

from __future__ import annotations

import ast
from typing import Final

__all__ = ["label_notation", "notation"]

_SUPERSCRIPT: Final = str.maketrans("0123456789-", "⁰¹²³⁴⁵⁶⁷⁸⁹⁻")
_NAMES: Final = {"pi": "π", "tau": "τ"}
#: Binding strength: a child that binds less than its parent is bracketed.
_SUM, _PRODUCT, _SIGN, _POWER, _ATOM = range(5)
_BINARY: Final[dict[type[ast.operator], tuple[str, int]]] = {
    ast.Add: (" + ", _SUM),
    ast.Sub: (" − ", _SUM),
    ast.Mult: ("·", _PRODUCT),
    ast.Div: ("/", _PRODUCT),
    ast.Mod: (" mod ", _PRODUCT),
    ast.Pow: ("^", _POWER),
}


def notation(expression: str) -> str:
    """``expression`` (Python syntax) in the usual notation, or as it is if it is not one."""
    try:
        tree = ast.parse(expression.strip(), mode="eval").body
        return _Writer(expression.strip()).write(tree)[0]
    except (SyntaxError, ValueError, KeyError):
        return expression


def label_notation(label: str) -> str:
    """A curve's label (``y = x**2``, ``x**2 + y**2 - 1 = 0``, ``x(t) = cos(t); y(t) = t**2``)
    with each of its sides in the usual notation; the parts of a parametric curve are
    joined with a comma."""
    parts = [" = ".join(notation(side) for side in part.split(" = ")) for part in label.split(";")]
    return ", ".join(p.strip() for p in parts)


class _Writer:
    def __init__(self, source: str) -> None:
        self.source = source

    def write(self, node: ast.expr) -> tuple[str, int]:
        """(text, binding strength) of ``node``."""
        if isinstance(node, ast.Constant):
            text = ast.get_source_segment(self.source, node) or repr(node.value)
            return text, _ATOM
        if isinstance(node, ast.Name):
            return _NAMES.get(node.id, node.id), _ATOM
        if isinstance(node, ast.UnaryOp):
            inner = self.bracket(node.operand, _SIGN)
            sign = {ast.USub: "−", ast.UAdd: "+"}[type(node.op)]
            return f"{sign}{inner}", _SIGN
        if isinstance(node, ast.Call):
            return self.call(node), _ATOM
        if isinstance(node, ast.BinOp):
            return self.binary(node)
        raise ValueError(f"not an expression of a curve: {ast.dump(node)}")

    def bracket(self, node: ast.expr, least: int, *, strict: bool = False) -> str:
        """``node``'s text, in brackets if it binds less than ``least`` (or as much, if
        ``strict``: the right side of ``−`` and ``/``)."""
        text, strength = self.write(node)
        return f"({text})" if strength < least or (strict and strength == least) else text

    def call(self, node: ast.Call) -> str:
        args = ", ".join(self.write(a)[0] for a in node.args)
        name = ast.get_source_segment(self.source, node.func) or "f"
        if name == "sqrt" and len(node.args) == 1:
            return f"√{self.bracket(node.args[0], _ATOM)}"
        if name == "abs" and len(node.args) == 1:
            return f"|{args}|"
        return f"{name}({args})"

    def binary(self, node: ast.BinOp) -> tuple[str, int]:
        symbol, strength = _BINARY[type(node.op)]
        if isinstance(node.op, ast.Pow):
            base = self.bracket(node.left, _ATOM)
            power = _integer(node.right)
            if power is not None:
                return base + power.translate(_SUPERSCRIPT), _POWER
            return f"{base}^{self.bracket(node.right, _ATOM)}", _POWER
        left = self.bracket(node.left, strength)
        right = self.bracket(node.right, strength, strict=isinstance(node.op, ast.Sub | ast.Div))
        if isinstance(node.op, ast.Mult) and _juxtaposed(node, left, right):
            return left + right, strength
        return left + symbol + right, strength


def _integer(node: ast.expr) -> str | None:
    """The text of an integer exponent (``2``, ``-1``), or None."""
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
        inner = _integer(node.operand)
        return None if inner is None or inner.startswith("-") else f"-{inner}"
    if isinstance(node, ast.Constant) and isinstance(node.value, int | float):
        value = node.value
        if float(value).is_integer() and abs(value) < 1000:
            return str(int(value))
    return None


def _juxtaposed(node: ast.BinOp, left: str, right: str) -> bool:
    """Whether a product is written without a sign: ``2x``, ``3x²``, ``2πt``, ``2cos(t)``,
    ``(x + 1)(x − 1)``."""
    number = isinstance(node.left, ast.Constant) or (
        isinstance(node.left, ast.BinOp)
        and isinstance(node.left.op, ast.Mult)
        and isinstance(node.left.left, ast.Constant)
        and isinstance(node.left.right, ast.Name)
    )
    symbol = isinstance(node.right, ast.Name | ast.Call) or (
        isinstance(node.right, ast.BinOp)
        and isinstance(node.right.op, ast.Pow)
        and isinstance(node.right.left, ast.Name)
    )
    return (number and (symbol or right.startswith("("))) or (
        left.endswith(")") and right.startswith("(")
    )

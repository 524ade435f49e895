"""The paper's scenarios, as `piezoviz demo` runs them: Table 1's parabola, Fig. 4's finer
steps on it and Fig. 5's quartic, each with the curve, the span, α and Δs of the paper."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final


@dataclass(frozen=True, slots=True)
class Scenario:
    """One of the paper's runs."""

    name: str
    title: str
    expression: str
    x0: float
    x_end: float
    alpha_deg: float
    ds: float


SCENARIOS: Final = (
    Scenario("table1", "Table 1: y = x², Δs = 1", "x**2", -2.0, 2.0, 120.0, 1.0),
    Scenario("fig4", "Fig. 4: y = x², Δs = 0.1", "x**2", -2.0, 2.0, 120.0, 0.1),
    Scenario(
        "fig5",
        "Fig. 5: quartic, α = 30°, Δs = 1",
        "1/14*(x+4)*(x+1)*(x-1)*(x-3)+0.5",
        -4.0,
        3.0,
        30.0,
        1.0,
    ),
)

"""The board's noise models: bounded (the default) and Gaussian, per move and per turn."""

from __future__ import annotations

import math
import random
import re

import numpy as np
import pytest

from piezoviz.board import BoardConfig, NoiseModel, motion
from piezoviz.cli import main
from planner import ExplicitCurve, plan
from transports.messages import Step
from transports.protocol import Direction, StepKind

MOVES = 4_000


def _moves(
    noise: float, model: NoiseModel, *, slip: float = 0.0, seed: int = 1
) -> tuple[np.ndarray, np.ndarray]:
    """(length / Δs, direction error rad) of MOVES moves of Δs = 0.1 from the origin along x."""
    integrate = motion(
        3, 90.0, 10.0, slip=slip, noise=noise, noise_model=model, rng=random.Random(seed)
    )
    move = Step(1, StepKind.MOVE, 1, Direction.NONE, 0.0, 0.1, 0.0, 0.0, 0.0)
    ends = np.array([integrate([move], 0.0, 0.0, 0.0, 0.0)[:2] for _ in range(MOVES)])
    return np.hypot(ends[:, 0], ends[:, 1]) / 0.1, np.arctan2(ends[:, 1], ends[:, 0])


def _turn(noise: float, model: NoiseModel, *, slip: float, seed: int) -> float:
    integrate = motion(
        3, 90.0, 10.0, slip=slip, noise=noise, noise_model=model, rng=random.Random(seed)
    )
    turn = Step(1, StepKind.ROTATE, 1, Direction.CCW, 50.0, 0.0, 0.0, 0.0, 0.0)
    return integrate([turn], 0.0, 0.0, 0.0, 0.0)[2]


def test_bounded_noise_never_exceeds_its_bound_and_fills_it() -> None:
    noise, slip = 0.05, 0.02
    length, direction = _moves(noise, NoiseModel.BOUNDED, slip=slip)
    relative = length / (1.0 - slip) - 1.0
    assert np.abs(relative).max() <= noise * (1 + 1e-12)
    assert np.abs(direction).max() <= noise * (1 + 1e-12)
    # Uniform over the whole interval: both ends reached, centred on the commanded move.
    for err in (relative, direction):
        assert err.min() < -0.98 * noise
        assert err.max() > 0.98 * noise
        assert abs(err.mean()) < 0.05 * noise
        assert err.std() == pytest.approx(noise / math.sqrt(3), rel=0.05)


def test_a_bounded_turn_only_slips() -> None:
    for seed in range(20):
        assert _turn(0.05, NoiseModel.BOUNDED, slip=0.02, seed=seed) == pytest.approx(49.0)


def test_gaussian_noise_is_a_sigma_with_no_largest_error() -> None:
    noise = 0.01
    length, direction = _moves(noise, NoiseModel.GAUSSIAN)
    for err in (length - 1.0, direction):
        assert err.std() == pytest.approx(noise, rel=0.05)
        assert np.mean(np.abs(err) > noise) == pytest.approx(0.317, abs=0.03)  # P(|g| > 1)
        assert np.abs(err).max() > 3 * noise
    turns = {_turn(noise, NoiseModel.GAUSSIAN, slip=0.0, seed=s) for s in range(10)}
    assert len(turns) == 10  # a Gaussian turn is noisy too
    assert all(abs(t - 50.0) < 50.0 * 5 * noise for t in turns)


def test_noise_is_reproducible_by_seed_and_model() -> None:
    a = _moves(0.05, NoiseModel.BOUNDED, seed=4)
    b = _moves(0.05, NoiseModel.BOUNDED, seed=4)
    c = _moves(0.05, NoiseModel.BOUNDED, seed=5)
    g = _moves(0.05, NoiseModel.GAUSSIAN, seed=4)
    assert np.array_equal(a[1], b[1])
    assert not np.array_equal(a[1], c[1])
    assert not np.array_equal(a[1], g[1])


def test_the_default_model_is_bounded() -> None:
    assert BoardConfig().noise_model == NoiseModel.BOUNDED
    ideal = motion(3, 90.0, 10.0, noise=0.05)  # no rng: the ideal robot
    move = Step(1, StepKind.MOVE, 1, Direction.NONE, 0.0, 0.1, 0.0, 0.0, 0.0)
    assert ideal([move], 0.0, 0.0, 0.0, 0.0)[:2] == pytest.approx((0.1, 0.0))


@pytest.mark.parametrize(
    ("kwargs", "says"),
    [
        ({"noise": 1.0}, r"noise must be a bound in \[0, 1\)"),
        ({"noise": -0.1}, r"noise must be a bound"),
        ({"noise": math.nan}, r"noise must be a bound"),
        ({"noise": -0.1, "noise_model": NoiseModel.GAUSSIAN}, "standard deviation"),
        ({"noise": math.inf, "noise_model": NoiseModel.GAUSSIAN}, "standard deviation"),
        ({"noise_model": "uniform"}, "noise_model must be one of bounded, gaussian"),
    ],
)
def test_a_bad_noise_is_refused(kwargs: dict[str, object], says: str) -> None:
    with pytest.raises(ValueError, match=says):
        BoardConfig(**kwargs)  # type: ignore[arg-type]


def test_a_gaussian_sigma_may_be_large() -> None:
    assert BoardConfig(noise=2.0, noise_model=NoiseModel.GAUSSIAN).imperfect


def test_the_board_command_documents_and_checks_the_noise_model(
    capsys: pytest.CaptureFixture[str],
) -> None:
    with pytest.raises(SystemExit):
        main(["board", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "each move's direction off by at most N rad and its length by at most N" in text
    assert "--noise-model {bounded,gaussian}" in text
    code = main(["board", "--transport", "zenoh", "--noise-model", "uniform"])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert len(err.splitlines()) == 1
    assert "uniform" in err


def _largest_tracking_error(out: str) -> float:
    found = re.search(r"tracking error largest (\S+) mm", out)
    assert found is not None, out
    return float(found.group(1))


def test_run_closed_loop_takes_either_model(capsys: pytest.CaptureFixture[str]) -> None:
    """`run --closed-loop` on its internal board: the bounded model stays within the closed
    loop's bound at noise 0.2; the Gaussian one (same seed) draws other, unbounded errors."""
    largest = {}
    for model in NoiseModel:
        code = main(
            ["run", "--closed-loop", "--transport", "loopback", "--bench", f"nm-{model}",
             "--ds", "0.1", "--slip", "0.02", "--noise", "0.2", "--noise-model", model,
             "--seed", "2"]
        )  # fmt: skip
        out = capsys.readouterr().out
        assert code == 0, out
        largest[model] = _largest_tracking_error(out)
    planned = plan(ExplicitCurve("x**2", -2, 2), ds=0.1).max_error
    assert largest[NoiseModel.BOUNDED] <= 2 * (0.02 + 0.2) * 0.1 + planned
    assert largest[NoiseModel.GAUSSIAN] != largest[NoiseModel.BOUNDED]

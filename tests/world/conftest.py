"""Small run configs for the world's tests (aggregation example, a dozen robots)."""
import numpy as np
import pytest

AGG = "agents.examples.aggregate:Aggregate"


def _make_config(n=12, seed=1, max_time=10.0, model="khepera", **world):
    rng = np.random.default_rng(np.random.SeedSequence([seed, 77]))
    xy = rng.uniform(-1.5, 1.5, (n, 2))
    robots = [{"id": i, "role": "worker", "script": AGG, "localization": i % 4 == 0,
               "x": float(x), "y": float(y), "theta": float(rng.uniform(-np.pi, np.pi))}
              for i, (x, y) in enumerate(xy)]
    return {"seed": seed, "max_time": max_time, "robots": robots,
            "world": {"model": model, "record_every": 1, **world}}


@pytest.fixture
def make_config():
    """``make_config(n=12, seed=1, max_time=10.0, model="khepera", **world)``."""
    return _make_config


@pytest.fixture
def config():
    return _make_config()

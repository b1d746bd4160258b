"""What the model-criticism tests share (tests/test_check_*.py; fixtures in conftest.py).

Synthetic databases of 40 barrier tests whose truth includes an effect the
check is not told about (bayes_sideswipe.synthetic). Fixed seed 100: the
first seed of bench/hidden_effect_sweep.py, which prints power and coverage
over many seeds.
"""

from pathlib import Path

USER_EFFECT = str(Path(__file__).resolve().parents[1] / "examples" / "effects" / "gyro_bias.py")
SEED = 100
MODERATE = {"tire_impulse": {"tau": 1.0}, "contact_moment": {"lam": 0.1}, "marker_offset": {"dx": 0.35, "dy": 0.25}}

"""The battery's compiled step (autopilot/battery_kernel.py) against the numpy formulas it replaced, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from imflysim.autopilot.battery import _CURVE, _SOC, BatteryBank

AVIONICS_A = 0.4


def _numpy_lipo_curve(soc: np.ndarray) -> np.ndarray:
    soc = np.clip(soc, 0.0, 1.0)
    seg = np.minimum((soc[:, None] >= _SOC[1:-1]).sum(axis=1), len(_SOC) - 2)
    x0, y0 = _SOC[seg], _CURVE[seg]
    return y0 + (_CURVE[seg + 1] - y0) * (soc - x0) / (_SOC[seg + 1] - x0)


def _numpy_update(b: dict, multicopter: bool, controls: np.ndarray, armed: np.ndarray, dt_s: float) -> None:
    """``BatteryBank.update`` as numpy code, before the kernel (commit c7ab317)."""
    if multicopter:
        u = np.clip(controls, 0.0, 1.0)
        power = b["power_max_w"] * np.mean(u**1.5, axis=1)
    else:
        power = b["power_max_w"] * np.clip(controls[:, 3], 0.0, 1.0)
    power = np.where(armed, power, 0.0)
    cap = np.where(b["capacity"] > 0, b["capacity"], np.inf)
    ocv = b["cells"] * (b["v_empty"] + (b["v_charged"] - b["v_empty"]) * _numpy_lipo_curve(b["remaining"]))
    current = power / np.maximum(ocv, 1.0) + AVIONICS_A
    b["consumed_mah"] = b["consumed_mah"] + current * dt_s / 3.6
    b["remaining"] = np.clip(1.0 - b["consumed_mah"] / cap, 0.0, 1.0)
    b["current_a"] = current
    b["voltage_v"] = np.maximum(ocv - current * np.maximum(b["r_int"], 0.0) * b["cells"], 0.0)


FIELDS = ("power_max_w", "capacity", "cells", "v_charged", "v_empty", "r_int", "consumed_mah", "remaining")


@pytest.mark.parametrize("multicopter", [True, False])
@pytest.mark.parametrize("n", [1, 3, 100])
def test_the_kernel_step_gives_the_numpy_formulas_bits(multicopter, n):
    rng = np.random.default_rng(n + 7 * multicopter)
    bank = BatteryBank(n, multicopter, rng.uniform(100.0, 600.0, n))
    bank.capacity[:] = rng.choice([0.0, 800.0, 5000.0], n)  # 0: no capacity (never drains)
    bank.cells[:] = rng.choice([1.0, 3.0, 6.0], n)
    bank.r_int[:] = rng.choice([-0.01, 0.0, 0.005, 0.2], n)  # a negative resistance counts as 0
    bank.capacity[-1] = 50.0  # a small pack: it drains through every segment of the curve to empty
    ref = {name: np.array(getattr(bank, name), dtype=float) for name in FIELDS}
    for step in range(400):  # long enough to drain the small packs through every segment of the curve to empty
        controls = rng.uniform(-0.2, 1.2, (n, 4))  # out-of-range commands are clipped
        controls[rng.random((n, 4)) < 0.05] = -0.0
        controls = np.asfortranarray(controls) if step % 2 else controls  # a non-contiguous input too
        armed = rng.random(n) < 0.9
        if n > 1 and step == 200:
            controls[0, 3] = np.nan  # a NaN command (vehicle 0 only: it poisons its pack) propagates as numpy's does
            armed[0] = True
        dt = 1 / 30 if step % 50 else 0.0
        dt *= 20.0  # large steps: the packs empty within the run
        _numpy_update(ref, multicopter, controls, armed, dt)
        bank.update(controls, armed, dt)
        for name in ("consumed_mah", "remaining", "current_a", "voltage_v"):
            got = np.asarray(getattr(bank, name))
            np.testing.assert_array_equal(got.view(np.int64), ref[name].view(np.int64), err_msg=f"{name}, step {step}")
    assert ref["remaining"][-1] == 0.0  # the small pack went through the curve down to empty
    assert n == 1 or np.isnan(ref["remaining"][0])


def test_update_hands_out_new_arrays():
    """A snapshot may hold the previous step's remaining charge, current and voltage: the step never writes them."""
    bank = BatteryBank(4, True)
    before = bank.remaining, bank.current_a, bank.voltage_v
    copies = [a.copy() for a in before]
    bank.update(np.full((4, 4), 0.6), np.ones(4, dtype=bool), 1.0)
    for old, copy, new in zip(before, copies, (bank.remaining, bank.current_a, bank.voltage_v)):
        assert new is not old
        np.testing.assert_array_equal(old, copy)
    assert (bank.remaining < 1.0).all()

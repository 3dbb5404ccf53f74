"""A simple battery: capacity, current drawn from the throttle/thrust, a LiPo voltage curve.

Current = power / voltage + avionics; the power is the airframe's from its throttle:
multicopter rotors P = P_max·mean(u_i^1.5) (ideal induced power ∝ thrust^1.5, thrust
∝ u in our rotor model), fixed wing P = P_max·throttle (JSBSim's electric engine makes
shaft power ∝ throttle). P_max is the model's ``electric_power_max_w`` (``imflysim.yaml``),
or the default of its type (our F450-class quad's and 2 m trainer's).
Voltage = n_cells·(V_empty + (V_charged − V_empty)·curve(soc)) − I·R. Vectorised over a group; BAT1_* parameters
per vehicle. A step is one compiled kernel over the group (``battery_kernel.py``).
"""

from __future__ import annotations

import numpy as np

from imflysim.autopilot.battery_kernel import battery_step, lipo_curve_many

MC_POWER_MAX_W = 450.0  # 4 × 7.15 N rotors: ideal induced power / (FM 0.6 · motor 0.8)
FW_POWER_MAX_W = 300.0  # 225 W shaft at 75 % motor/ESC efficiency (aircraft/README.md)

# normalised LiPo open-circuit curve: state of charge → (V - V_empty)/(V_charged - V_empty)
_SOC = np.array([0.0, 0.05, 0.1, 0.2, 0.4, 0.6, 0.8, 0.95, 1.0])
_CURVE = np.array([0.0, 0.25, 0.42, 0.55, 0.68, 0.78, 0.88, 0.97, 1.0])


def lipo_curve(soc: np.ndarray) -> np.ndarray:
    """The open-circuit curve at ``soc`` (clipped to 0..1), piecewise linear (the kernel's, as the step uses it).

    ``np.interp`` would do, but it lets go of the GIL for a microsecond on every call;
    such short releases, once per snapshot on the simulation thread, keep a thread
    waiting for the GIL (the MAVLink I/O thread) from ever getting it — CPython wakes
    the waiter, the simulation thread takes the GIL back first, and the waiter's switch
    timeout starts over. The kernel holds the GIL.
    """
    return lipo_curve_many(np.ascontiguousarray(soc, dtype=np.float64), _SOC, _CURVE)


def default_power_max_w(multicopter: bool) -> float:
    """P_max of a model that does not give its own ``electric_power_max_w``: its vehicle type's."""
    return MC_POWER_MAX_W if multicopter else FW_POWER_MAX_W


class BatteryBank:
    def __init__(self, n: int, multicopter: bool, power_max_w: np.ndarray | None = None):
        self.multicopter = multicopter
        self.power_max_w = (
            np.full(n, default_power_max_w(multicopter))
            if power_max_w is None
            else np.asarray(power_max_w, dtype=float)
        )
        self.consumed_mah = np.zeros(n)
        self.current_a = np.zeros(n)
        self.voltage_v = np.zeros(n)
        self.remaining = np.ones(n)
        self.capacity = np.full(n, 5000.0)
        self.cells = np.full(n, 3.0)
        self.v_charged = np.full(n, 4.05)
        self.v_empty = np.full(n, 3.6)
        self.r_int = np.full(n, 0.005)
        self.update(np.zeros((n, 4)), np.zeros(n, dtype=bool), 0.0)

    def update(self, controls: np.ndarray, armed: np.ndarray, dt_s: float) -> None:
        """One step: the current drawn at ``controls`` ((n, 4): the rotors' commands, or a fixed wing's controls
        with the throttle in column 3) by the ``armed`` vehicles over ``dt_s``. ``remaining``, ``current_a`` and
        ``voltage_v`` become new arrays (a snapshot may hold the previous ones)."""
        n = len(self.consumed_mah)
        remaining, current, voltage = np.empty(n), np.empty(n), np.empty(n)
        remaining[:] = self.remaining
        battery_step(
            self.multicopter,
            np.ascontiguousarray(controls, dtype=np.float64),
            np.ascontiguousarray(armed, dtype=np.bool_),
            float(dt_s),
            self.power_max_w,
            self.capacity,
            self.cells,
            self.v_charged,
            self.v_empty,
            self.r_int,
            _SOC,
            _CURVE,
            self.consumed_mah,
            remaining,
            current,
            voltage,
        )
        self.remaining, self.current_a, self.voltage_v = remaining, current, voltage

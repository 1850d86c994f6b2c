#!/usr/bin/env python3
"""Reference traces from the CommonRoad vehicle models for the plant validation test.

Runs the single-track drift model (STD) and the multi-body model (MB) of
commonroad-vehicle-models, parameter set 2 (BMW 320i), through the ISO 7401 step steer
(steering-wheel angle ramped to AMPLITUDE deg in 0.25 s from 1.0 s, road-wheel angle =
steering-wheel angle / 16) at 100 km/h with a PI speed hold on the acceleration input,
integrated with classical RK4 at a fixed 1 ms step, and prints JSON on stdout. The
driver is the plant's own: a PI speed hold up to the steer, then the longitudinal input
held where it was (the plant holds its throttle; CommonRoad's input is an acceleration).

  {"dt": ..., "runs": [{"model": "std", "amplitude_deg": 5.0,
                        "t": [...], "steer_sw": [...], "yaw_rate": [...],
                        "lateral_acceleration": [...], "sideslip": [...], "speed": [...]}, ...]}

Units SI (s, rad, rad/s, m/s^2, m/s), ISO 8855 signs. Only the CommonRoad steering-rate
limit is raised (0.4 rad/s is a motion-planning constraint; the standard's 0.436 rad/s
road-wheel rate would otherwise be clipped), so both models see the same input.

For amplitudes up to 10 deg (the linear range) three more MB runs separate the two
places where the published MB differs from a consistent multi-body car:

- "mb_no_camber": MB with every camber-dependent tyre coefficient zeroed (p_hy1, p_hy3,
  p_vy1, p_vy3, p_dy3, r_vy3; CommonRoad multiplies p_hy1 and p_vy1 by sign(gamma)).
- "mb_unsprung_yaw_no_camber": as mb_no_camber, and the yaw equation takes the moment of
  the unsprung masses' lateral inertia forces about the sprung centre of gravity, which
  the published yaw equation (tyre moments about the sprung centre of gravity, sumN /
  I_z) leaves out: I_z r' = sumN - a sumY_uf + b sumY_ur, with sumY_u = m_u (v_yu' + r v_x)
  from MB's own unsprung lateral equations. Without it the front unsprung mass is carried
  with no yaw moment, which is an understeer of its own (-3.5 % gain at 5 deg).
- "mb_consistent": that yaw equation and the camber handed to the tyre in the tyre
  formula's own sign. MB's wheels named left sit at y = -T/2 of its ISO planar frame
  (their speed is v_x + r T/2) and its roll angle x[6] is positive when that side rises,
  so x[6] is minus the ISO roll, and gamma = x[6] +- D z (the wheel's lean) comes out
  negative when the wheel tops lean to -y. The tyre coefficients are ISO-W (K_y p_hy3 +
  p_vy3 Fz = -1.02 Fz per rad: positive gamma, top to -y, pushes to -y), so the published
  MB makes wheels leaning out of the turn push into it (+7 % gain at 5 deg instead of
  -6 %). mb_consistent negates gamma at the tyre calls.

For the same amplitudes "steady_state_checks" reports, for the published MB and for
mb_consistent, facts of the steady turn at the end of the step steer that need no sign
convention (see steady_state_checks): whether the body rolls out of the turn, which way
the camber of that roll makes the outer front wheel push, and the tyres' yaw moment
about the whole car's centre of gravity.

Usage: reference.py [AMPLITUDE_DEG ...]   (default: 5 100)
"""
import contextlib
import json
import math
import sys

from vehiclemodels.init_mb import init_mb
from vehiclemodels.init_std import init_std
from vehiclemodels.parameters_vehicle2 import parameters_vehicle2
import vehiclemodels.vehicle_dynamics_mb as mb_module
from vehiclemodels.vehicle_dynamics_mb import vehicle_dynamics_mb
from vehiclemodels.vehicle_dynamics_std import vehicle_dynamics_std

DT = 0.001
DURATION = 5.0
START = 1.0
RAMP = 0.25
RATIO = 16.0
SPEED = 100.0 / 3.6
KP = 2.0  # speed hold: acceleration per speed error [1/s]
KI = 1.0  # [1/s^2]
RECORD_EVERY = 5  # samples every 5 ms keep the JSON small


def steer_sw(t, amplitude):
    return amplitude * min(max((t - START) / RAMP, 0.0), 1.0)


def steer_rate_road(t, amplitude):
    """Road-wheel steering velocity over the step that starts at t (ramps align with steps)."""
    return amplitude / RATIO / RAMP if START - 1e-9 <= t < START + RAMP - 1e-9 else 0.0


def rk4(f, x, u, p):
    k1 = f(list(x), u, p)
    k2 = f([xi + 0.5 * DT * ki for xi, ki in zip(x, k1)], u, p)
    k3 = f([xi + 0.5 * DT * ki for xi, ki in zip(x, k2)], u, p)
    k4 = f([xi + DT * ki for xi, ki in zip(x, k3)], u, p)
    return [xi + DT / 6.0 * (a + 2 * b + 2 * c + d) for xi, a, b, c, d in zip(x, k1, k2, k3, k4)], k1


MB_VARIANTS = ("mb_no_camber", "mb_unsprung_yaw_no_camber", "mb_consistent")
CAMBER_TERMS = ("p_hy1", "p_hy3", "p_vy1", "p_vy3", "p_dy3", "r_vy3")


class IsoCamberTyre:
    """CommonRoad's tyre functions with the inclination negated (see the module doc)."""

    def __init__(self, tyre):
        self.tyre = tyre

    def formula_longitudinal(self, kappa, gamma, f_z, p):
        return self.tyre.formula_longitudinal(kappa, -gamma, f_z, p)

    def formula_lateral(self, alpha, gamma, f_z, p):
        return self.tyre.formula_lateral(alpha, -gamma, f_z, p)

    def formula_longitudinal_comb(self, kappa, alpha, f0_x, p):
        return self.tyre.formula_longitudinal_comb(kappa, alpha, f0_x, p)

    def formula_lateral_comb(self, kappa, alpha, gamma, mu_y, f_z, f0_y, p):
        return self.tyre.formula_lateral_comb(kappa, alpha, -gamma, mu_y, f_z, f0_y, p)


@contextlib.contextmanager
def iso_camber(enabled):
    saved = mb_module.tireModel
    if enabled:
        mb_module.tireModel = IsoCamberTyre(saved)
    try:
        yield
    finally:
        mb_module.tireModel = saved


def mb_unsprung_yaw(x, u, p):
    """MB with the unsprung masses' lateral inertia moment in the yaw equation."""
    f = vehicle_dynamics_mb(x, u, p)
    if abs(x[3]) >= 0.1:  # MB's kinematic low-speed branch has no unsprung terms
        lateral_front = p.m_uf * (f[15] + x[5] * x[3])
        lateral_rear = p.m_ur * (f[20] + x[5] * x[3])
        f[5] -= (p.a * lateral_front - p.b * lateral_rear) / p.I_z
    return f


def run(model, amplitude_deg):
    with iso_camber(model == "mb_consistent"):
        return run_model(model, amplitude_deg)[0]


def wheel_loads(x, p):
    """MB's vertical tyre forces (its own formula) by wheel name."""
    def load(z_u, roll_u, track, side):
        return (z_u + p.R_w * (math.cos(roll_u) - 1) + side * 0.5 * track * math.sin(roll_u)) * p.K_zt
    return {
        "LF": load(x[16], x[13], p.T_f, -1.0),
        "RF": load(x[16], x[13], p.T_f, 1.0),
        "LR": load(x[21], x[18], p.T_r, -1.0),
        "RR": load(x[21], x[18], p.T_r, 1.0),
    }


def front_spring_deflections(x, p):
    """MB's front suspension deflections (negative = compressed) by wheel name."""
    common = (p.h_s - p.R_w + x[16] - x[11]) / math.cos(x[6]) - p.h_s + p.R_w + p.a * x[8]
    return {
        "LF": common + 0.5 * (x[6] - x[13]) * p.T_f,
        "RF": common - 0.5 * (x[6] - x[13]) * p.T_f,
    }


def steady_state_checks(model, amplitude_deg):
    """Facts about a steady turn of an MB variant that need no sign convention.

    At the end of the step steer the car turns steadily. Which front wheel is the outer
    one is read from the loads (the outer wheel carries more), which way the body leans
    from the springs (the outer side is compressed when the body rolls out of the turn).
    The part of every wheel's inclination that comes from the body roll (MB's x[6], the
    same for all four wheels) is handed to the tyre alone, at zero slip: a wheel that
    leans out of the turn with the body has to push out of the turn (camber thrust acts
    towards the side the wheel top leans to). "pushes_towards_centre" compares that
    force's sign with the lateral acceleration's.

    The whole car's yaw balance: in a steady turn the tyres' yaw moment about the whole
    car's centre of gravity is zero (the masses' centripetal forces have no moment
    about it). MB's yaw equation balances the tyres' moment about the sprung mass's
    centre instead (sumN = 0 when r' = 0), which sits x_cg = (m_uf a - m_ur b) / m from
    the whole car's; the residual about the whole car's centre is then
    -x_cg * sum(F_y) = -x_cg * m * a_y, reported next to the front axle's moment.
    """
    with iso_camber(model == "mb_consistent"):
        _, (x, u, p, f) = run_model(model, amplitude_deg)
        dx = f(list(x), u, p)
        tyre = mb_module.tireModel
        loads = wheel_loads(x, p)
        springs = front_spring_deflections(x, p)
        outer, inner = ("LF", "RF") if loads["LF"] > loads["RF"] else ("RF", "LF")
        roll_camber_force = tyre.formula_lateral(0.0, x[6], loads[outer], p.tire)[0]
    ay = dx[10] + x[5] * x[3]
    lateral_sum = (
        p.m_s * (dx[10] + x[5] * x[3])
        + p.m_uf * (dx[15] + x[5] * x[3])
        + p.m_ur * (dx[20] + x[5] * x[3])
    )
    x_cg = (p.m_uf * p.a - p.m_ur * p.b) / p.m
    front_axle_moment = p.m * ay * p.b / (p.a + p.b) * p.a
    return {
        "model": model,
        "amplitude_deg": amplitude_deg,
        "lateral_acceleration": ay,
        "yaw_acceleration": dx[5],
        "outer_front_wheel": outer,
        "outer_minus_inner_front_spring_deflection_m": springs[outer] - springs[inner],
        "body_rolls_out_of_the_turn": springs[outer] < springs[inner],
        "roll_camber_force_outer_front_n": roll_camber_force,
        "roll_camber_pushes_towards_centre": (roll_camber_force > 0) == (ay > 0),
        "whole_car_cg_offset_m": x_cg,
        "yaw_moment_residual_about_whole_car_cg_nm": -x_cg * lateral_sum
        if model == "mb"
        else None,
        "front_axle_yaw_moment_nm": front_axle_moment,
    }


def run_model(model, amplitude_deg):
    p = parameters_vehicle2()
    p.steering.v_max = 10.0
    p.steering.v_min = -10.0
    if model in ("mb_no_camber", "mb_unsprung_yaw_no_camber"):
        for name in CAMBER_TERMS:
            setattr(p.tire, name, 0.0)
    amplitude = math.radians(amplitude_deg)
    if model == "std":
        f = vehicle_dynamics_std
        x = init_std([0.0, 0.0, 0.0, SPEED, 0.0, 0.0, 0.0], p)
    else:
        f = vehicle_dynamics_mb if model in ("mb", "mb_no_camber") else mb_unsprung_yaw
        x = init_mb([0.0, 0.0, 0.0, SPEED, 0.0, 0.0, 0.0], p)
    integral = 0.0
    held = 0.0
    out = {k: [] for k in ("t", "steer_sw", "yaw_rate", "lateral_acceleration", "sideslip", "speed")}
    steps = int(round(DURATION / DT))
    for n in range(steps + 1):
        t = n * DT
        if model == "std":
            speed = x[3]
            beta = x[6]
        else:
            speed = math.hypot(x[3], x[10])
            beta = math.atan2(x[10], x[3])
        if t < START - 1e-9:
            error = SPEED - speed
            held = KP * error + integral
            integral += KI * error * DT
        u = [steer_rate_road(t, amplitude), held]
        try:
            if n == steps:
                dx = f(list(x), u, p)
            else:
                x_next, dx = rk4(f, x, u, p)
        except (ZeroDivisionError, ValueError, OverflowError) as err:
            # The MB model divides by wheel speeds that reach zero when it spins out;
            # report where it stopped instead of failing the whole reference.
            out["stopped_at"] = t
            out["stopped_because"] = repr(err)
            break
        if model == "std":
            # a_y = d(v sin beta)/dt + r v cos beta
            ay = dx[3] * math.sin(beta) + x[3] * math.cos(beta) * (dx[6] + x[5])
        else:
            ay = dx[10] + x[5] * x[3]
        if n % RECORD_EVERY == 0:
            out["t"].append(t)
            out["steer_sw"].append(steer_sw(t, amplitude))
            out["yaw_rate"].append(x[5])
            out["lateral_acceleration"].append(ay)
            out["sideslip"].append(beta)
            out["speed"].append(speed)
        if n < steps:
            x = x_next
            if not all(math.isfinite(v) for v in x):
                out["stopped_at"] = t
                out["stopped_because"] = "state not finite"
                break
    out["model"] = model
    out["amplitude_deg"] = amplitude_deg
    return out, (x, u, p, f)


def main():
    amplitudes = [float(a) for a in sys.argv[1:]] or [5.0, 100.0]
    p = parameters_vehicle2()
    runs = [run(model, a) for a in amplitudes for model in ("std", "mb")]
    runs += [run(model, a) for a in amplitudes if a <= 10.0 for model in MB_VARIANTS]
    checks = [
        steady_state_checks(model, a)
        for a in amplitudes
        if a <= 10.0
        for model in ("mb", "mb_consistent")
    ]
    json.dump(
        {
            "dt": DT,
            "record_every": RECORD_EVERY,
            "params": {
                "a": p.a,
                "b": p.b,
                "m": p.m,
                "p_ky1": p.tire.p_ky1,
                "steering_ratio": RATIO,
                "speed": SPEED,
            },
            "runs": runs,
            "steady_state_checks": checks,
        },
        sys.stdout,
    )
    sys.stdout.write("\n")


if __name__ == "__main__":
    main()

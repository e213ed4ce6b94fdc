"""Generate ``aircraft/zagi/Systems/propulsion.xml``: the Zagi's motor + propeller as a thrust table.

Model (docs/aircraft.md, "Propulsion"):

* Propeller: 10x6 thin-electric pusher, blade-element momentum theory
  (annulus momentum balance with Prandtl tip loss, swirl neglected) over a
  typical thin-electric planform, 6000 rpm section data (Re ~ 60k).
* Motor: brushless DC, three-constant model (Kv, winding resistance R,
  no-load current I0) on a 3S LiPo; the ESC applies throttle x battery
  voltage and does not regenerate (current >= 0).
* For every (axial airspeed, throttle) the rotor speed where motor torque
  equals propeller torque is solved; the thrust there is tabulated.
  The motor+propeller spin-up lag is added in the FCS (first-order, 0.1 s).

Run from the repository root (about a minute):

    .venv/bin/python aircraft/zagi/tools/make_propulsion.py

The generated file is checked in; this script documents where the numbers come from.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from scipy.optimize import brentq

# --- propeller: APC-style 10x6 thin electric --------------------------------
DIAMETER_M = 0.254  # 10 in
PITCH_M = 0.1524  # 6 in, constant geometric pitch (helical blade)
N_BLADES = 2
RHO_REF = 1.225  # BEMT evaluated at sea level; thrust scales with rho (CT form)
# chord / tip radius against r / tip radius (thin-electric planform, wide at mid-span)
CHORD_STATIONS = np.array([[0.15, 0.10], [0.30, 0.16], [0.50, 0.18], [0.70, 0.15], [0.90, 0.10], [1.00, 0.05]])
CL_SLOPE_PER_RAD = 5.5  # thin cambered section at low Reynolds number
ALPHA_ZERO_LIFT_RAD = math.radians(-3.0)
CL_MAX, CL_MIN = 1.1, -0.6
CD_MIN, CD_K, CL_CD_MIN = 0.025, 0.03, 0.3

# --- motor and battery: 2216-size 1000 Kv outrunner on 3S (~17 A, 190 W static) ----
KV_RPM_PER_V = 1000.0
R_OHM = 0.15
I0_A = 0.5
BATTERY_V = 11.1
RHO_TABLE = 1.218  # density at the 60 m operating altitude (ISA); see docs/aircraft.md

AIRSPEEDS_MPS = np.arange(0.0, 32.01, 2.0)
THROTTLES = np.round(np.arange(0.0, 1.0001, 0.05), 3)


def section(alpha_rad: float) -> tuple[float, float]:
    """(cl, cd) of the blade section: linear lift clipped at stall, parabolic drag, stall drag rise."""
    cl_lin = CL_SLOPE_PER_RAD * (alpha_rad - ALPHA_ZERO_LIFT_RAD)
    cl = min(max(cl_lin, CL_MIN), CL_MAX)
    cd = CD_MIN + CD_K * (cl - CL_CD_MIN) ** 2 + max(0.0, abs(cl_lin) - abs(cl)) ** 2 / CL_SLOPE_PER_RAD
    return cl, cd


def thrust_power(v_mps: float, n_rps: float, n_stations: int = 40) -> tuple[float, float]:
    """Thrust (N) and shaft power (W) at sea-level density, axial speed v (m/s), n rev/s."""
    radius = DIAMETER_M / 2
    omega = 2 * math.pi * n_rps
    edges = np.linspace(0.15 * radius, radius, n_stations + 1)
    thrust = torque = 0.0
    for r0, r1 in zip(edges[:-1], edges[1:]):
        r = 0.5 * (r0 + r1)
        dr = r1 - r0
        chord = np.interp(r / radius, CHORD_STATIONS[:, 0], CHORD_STATIONS[:, 1]) * radius
        pitch_angle = math.atan(PITCH_M / (2 * math.pi * r))
        ut = omega * r

        def loads(vi: float) -> tuple[float, float, float]:
            ua = v_mps + vi
            phi = math.atan2(ua, ut)
            cl, cd = section(pitch_angle - phi)
            w2 = ua * ua + ut * ut
            d_t = 0.5 * RHO_REF * w2 * N_BLADES * chord * (cl * math.cos(phi) - cd * math.sin(phi)) * dr
            d_q = 0.5 * RHO_REF * w2 * N_BLADES * chord * (cl * math.sin(phi) + cd * math.cos(phi)) * r * dr
            f_tip = N_BLADES * (radius - r) / (2 * r * max(math.sin(abs(phi)), 1e-6))
            tip_loss = (2 / math.pi) * math.acos(min(1.0, math.exp(-f_tip)))
            # annulus momentum balance (propeller and light windmill states)
            d_t_momentum = 4 * math.pi * r * RHO_REF * tip_loss * abs(ua) * vi * dr
            return d_t - d_t_momentum, d_t, d_q

        lo, hi = (-0.5 * v_mps + 1e-9 if v_mps > 0 else 0.0), 40.0
        if loads(lo)[0] * loads(hi)[0] > 0:  # no root: unloaded section, no induced velocity
            vi = 0.0
        else:
            vi = brentq(lambda x: loads(x)[0], lo, hi, xtol=1e-9)
        _, d_t, d_q = loads(vi)
        thrust += d_t
        torque += d_q
    return thrust, torque * omega


def coefficients(j_values: np.ndarray, rpm: float = 6000.0) -> tuple[np.ndarray, np.ndarray]:
    """CT(J), CP(J) of the propeller (for the documentation and tests)."""
    n = rpm / 60
    ct, cp = [], []
    for j in j_values:
        t, p = thrust_power(j * n * DIAMETER_M, n)
        ct.append(t / (RHO_REF * n**2 * DIAMETER_M**4))
        cp.append(p / (RHO_REF * n**3 * DIAMETER_M**5))
    return np.array(ct), np.array(cp)


def operating_point(v_mps: float, throttle: float, rho: float = RHO_TABLE) -> tuple[float, float, float]:
    """(thrust N, rotor rpm, electrical W) where motor torque balances propeller torque."""
    kv_rad = KV_RPM_PER_V * 2 * math.pi / 60  # rad/s per volt
    kt = 1.0 / kv_rad  # N m per amp
    v_in = throttle * BATTERY_V

    def current(n: float) -> float:
        return max(0.0, (v_in - 2 * math.pi * n / kv_rad) / R_OHM)

    def residual(n: float) -> float:
        _, p = thrust_power(v_mps, n)
        q_prop = p / (2 * math.pi * n) * rho / RHO_REF
        return kt * (current(n) - I0_A) - q_prop

    n_lo = max(v_mps / DIAMETER_M, 1.0)  # J = 1: the propeller windmills
    n_hi = max(v_in * KV_RPM_PER_V / 60, 1.5 * n_lo, 2.0)
    if residual(n_lo) < 0:  # motor friction beats the windmilling torque: free-wheel at J = 1
        t, _ = thrust_power(v_mps, n_lo)
        return t * rho / RHO_REF, n_lo * 60, 0.0
    n = brentq(residual, n_lo, n_hi, xtol=1e-6)
    t, _ = thrust_power(v_mps, n)
    return t * rho / RHO_REF, n * 60, v_in * current(n)


def main() -> None:
    table = np.array([[operating_point(v, thr)[0] for thr in THROTTLES] for v in AIRSPEEDS_MPS])
    header = "".join(f"{thr:8.2f}" for thr in THROTTLES)
    rows = "\n".join(f"        {v:5.1f} " + "".join(f"{t:8.3f}" for t in row) for v, row in zip(AIRSPEEDS_MPS, table))
    xml = f"""<?xml version="1.0"?>
<!-- Zagi propulsion: 10x6 pusher on a {KV_RPM_PER_V:.0f} Kv, {R_OHM} ohm, {I0_A} A outrunner, {BATTERY_V} V battery.
     Generated by aircraft/zagi/tools/make_propulsion.py (see docs/aircraft.md); do not edit by hand.
     Thrust (N) is tabulated against axial airspeed (m/s, rows) and throttle (0..1, columns)
     at rho = {RHO_TABLE} kg/m^3 and scaled by the actual density ratio. -->
<system name="zagi_propulsion">
  <channel name="Propulsion">
    <!-- motor + propeller spin-up: first-order lag, time constant 0.1 s -->
    <lag_filter name="propulsion/zagi/throttle-eff-norm">
      <input> fcs/throttle-pos-norm </input>
      <c1> 10 </c1>
      <clipto> <min> 0 </min> <max> 1 </max> </clipto>
    </lag_filter>
    <fcs_function name="propulsion/zagi/u-aero-mps">
      <function> <product> <property> velocities/u-aero-fps </property> <value> 0.3048 </value> </product> </function>
    </fcs_function>
    <fcs_function name="propulsion/zagi/thrust-lbs">
      <function>
        <product>
          <value> 0.224809 </value> <!-- N to lbf -->
          <quotient> <property> atmosphere/rho-slugs_ft3 </property> <value> {RHO_TABLE / 515.3788:.9f} </value> </quotient>
          <table>
            <independentVar lookup="row"> propulsion/zagi/u-aero-mps </independentVar>
            <independentVar lookup="column"> propulsion/zagi/throttle-eff-norm </independentVar>
            <tableData>
             {header}
{rows}
            </tableData>
          </table>
        </product>
      </function>
    </fcs_function>
  </channel>
</system>
"""
    out = Path(__file__).resolve().parents[1] / "Systems" / "propulsion.xml"
    out.parent.mkdir(exist_ok=True)
    out.write_text(xml)


if __name__ == "__main__":
    main()

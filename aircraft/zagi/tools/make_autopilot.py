"""Generate the Zagi's JSBSim autopilot and guidance (``aircraft/zagi/systems/ap_*.xml``).

Run from the repository root: ``python aircraft/zagi/tools/make_autopilot.py`` (``--check`` exits 1
if a committed file differs from what this writes). The XML is generated so that every constant is
written with 17 significant digits (``repr``, so it reads back as the same double) and every
expression is written in the same operation order as the Python reference
(``sim/vehicle/autopilot.py``, ``sim/vehicle/guidance.py``, ``LocalFrame.ned_from_geodetic_rad`` in
``sim/vehicle/fdm.py``): JSBSim's ``<sum>`` / ``<product>`` fold left to right from 0.0 / 1.0, so
``a + b + c`` is ``<sum> a b c </sum>``. The default gains are ``AutopilotGains()`` and the default
limits their derived values, computed here by ``Autopilot`` itself; ``sim/vehicle/jsbsim_autopilot.py``
overwrites them (and the trim) at engagement, so Python and XML share one source of truth.
Property contract, timing and design: docs/aircraft.md, "The autopilot in JSBSim XML".
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[2]
OUT = HERE.parent / "systems"
sys.path.insert(0, str(ROOT))

from sim.vehicle.fdm import _WGS84_A_M, _WGS84_E2, FT_M, SURFACE_NORM_RAD  # noqa: E402 (after the repository root is put on sys.path (run as a script))

PI = math.pi
TWO_PI = 2.0 * math.pi
MAX_WAYPOINTS = 32
GRAVITY_MPS2 = 9.80665  # sim.vehicle.guidance.GRAVITY_MPS2 (checked by tests/test_jsbsim_autopilot.py)


# --- tiny XML expression builders (each returns a string) -----------------------------------------
def v(x: float) -> str:
    return f"<v>{float(x)!r}</v>"


def p(name: str) -> str:
    return f"<p>{name}</p>"


def _arg(a) -> str:
    if isinstance(a, (int, float)):
        return v(a)
    if a.startswith("<"):
        return a
    return p(a)


def op(name: str, *args) -> str:
    return f"<{name}>" + " ".join(_arg(a) for a in args) + f"</{name}>"


def add(*a):
    return op("sum", *a)


def sub(*a):
    return op("difference", *a)


def mul(*a):
    return op("product", *a)


def div(a, b):
    return op("quotient", a, b)


def neg(a):
    return mul(-1.0, a)  # (1.0 * -1.0) * a == -a exactly


def ifthen(c, a, b):
    return op("ifthen", c, a, b)


def lt(a, b):
    return op("lt", a, b)


def gt(a, b):
    return op("gt", a, b)


def ge(a, b):
    return op("ge", a, b)


def le(a, b):
    return op("le", a, b)


def eq(a, b):
    return op("eq", a, b)


def and_(*a):
    return op("and", *a)


def or_(*a):
    return op("or", *a)


def not_(a):
    return op("not", a)


def sat(x, lo, hi) -> str:
    """Python's ``_sat``: lo if x < lo else hi if x > hi else x (x should be a property: read 3 times)."""
    return ifthen(lt(x, lo), lo, ifthen(gt(x, hi), hi, x))


def pymax(a, b) -> str:
    """Python's max(a, b) (b if b > a else a); JSBSim's <max> folds the same way from -inf."""
    return op("max", a, b)


class Channel:
    def __init__(self, name: str, execute: str | None = None, comment: str = "") -> None:
        self.name, self.execute, self.comment = name, execute, comment
        self.items: list[str] = []

    def fn(self, name: str, expr: str, *, outputs=(), comment: str = "", clip=None) -> None:
        lines = []
        if comment:
            lines.append(f"      <!-- {comment} -->")
        lines.append(f'      <fcs_function name="{name}">')
        lines.append(f"        <function> {expr} </function>")
        if clip is not None:
            lines.append(f"        <clipto> <min> {clip[0]!r} </min> <max> {clip[1]!r} </max> </clipto>")
        for o in outputs:
            lines.append(f"        <output> {o} </output>")
        lines.append("      </fcs_function>")
        self.items.append("\n".join(lines))

    def note(self, text: str) -> None:
        self.items.append(f"      <!-- {text} -->")

    def wrap(self, name: str, x: str, comment: str = "") -> None:
        """name = wrap_pi(x) = (x + pi) % 2 pi - pi with Python's floored %: C fmod, + 2 pi if negative."""
        self.fn(f"{name}-fmod", op("fmod", add(x, PI), TWO_PI), comment=comment or f"{name} = wrap_pi(...)")
        self.fn(name, sub(ifthen(lt(f"{name}-fmod", 0.0), add(f"{name}-fmod", TWO_PI), f"{name}-fmod"), PI))

    def pi_loop(self, pre: str, gains: str, err: str, bias, d_term=None, out_name=None) -> str:
        """``_PI.__call__``: u = bias + kp e + ki I - d; out = sat(u, lo, hi); I += e dt unless that deepens
        saturation, clamped to +-i_limit. Returns the output property."""
        kp, ki, lo, hi, il = (f"{gains}/{k}" for k in ("kp", "ki", "lo", "hi", "i-limit"))
        integ = f"{pre}/integral"
        u = add(bias, mul(kp, err), mul(ki, integ))
        self.fn(f"{pre}/u", sub(u, d_term) if d_term is not None else u)
        out = out_name or f"{pre}/out"
        self.fn(out, sat(f"{pre}/u", lo, hi))
        self.fn(f"{pre}/integral-next", add(integ, mul(err, "ap/dt-s")))
        windup = or_(and_(ge(f"{pre}/u", hi), gt(err, 0.0)), and_(le(f"{pre}/u", lo), lt(err, 0.0)))
        self.fn(
            integ,
            ifthen(and_(gt(ki, 0.0), not_(windup)), sat(f"{pre}/integral-next", neg(il), il), integ),
            comment="conditional integration (anti-windup), clamped",
        )
        return out

    def xml(self) -> str:
        ex = f' execute="{self.execute}"' if self.execute else ""
        head = f'  <channel name="{self.name}"{ex}>'
        c = [f"    <!-- {self.comment} -->"] if self.comment else []
        return "\n".join([head, *c, *self.items, "  </channel>"])


def system(name: str, doc: str, props: list[tuple[str, float, str]], channels: list[Channel]) -> str:
    out = [
        '<?xml version="1.0"?>',
        "<!-- " + doc.strip() + "\n     Generated by aircraft/zagi/tools/make_autopilot.py; do not edit by hand. -->",
        f'<system name="{name}">',
    ]
    for prop, value, comment in props:
        c = f"  <!-- {comment} -->" if comment else ""
        out.append(f'  <property value="{float(value)!r}"> {prop} </property>{c}')
    out.extend(ch.xml() for ch in channels)
    out.append("</system>")
    return "\n".join(out) + "\n"


# --- defaults: AutopilotGains() through Autopilot's own arithmetic --------------------------------
def default_parameters() -> list[tuple[str, float, str]]:
    from sim.vehicle.jsbsim_autopilot import autopilot_parameters
    from sim.vehicle.autopilot import Autopilot
    from sim.vehicle.fdm import ControlInputs, TrimResult

    # placeholder trim (the script's trim capture or the Python wrapper overwrites it)
    trim = TrimResult(13.0, 0.0, 0.0, ControlInputs(0.0, 0.0, 0.5))
    params = autopilot_parameters(Autopilot(trim, fdm_rate_hz=100))
    return [(k, val, "") for k, val in params.items()]


def setup_file() -> str:
    props: list[tuple[str, float, str]] = [
        ("ap/engaged", 0, "1: the XML autopilot flies (surface and throttle commands), 0: Python does"),
        ("ap/mode", 0, "0 course hold, 1 orbit, 2 waypoints, 3 lawnmower"),
        ("ap/sampling", 0, "1: sample the state at the end of every frame (ap/s/*); needed while engaged"),
        ("ap/capture-trim", 0, "1: copy the trim (elevator, throttle, pitch) into ap/trim/* this frame"),
        ("ap/frame", 0, "frame counter, 0 .. ap/decimation - 1; the autopilot ticks at 0"),
        ("ap/tick", 0, "1 in the frames the autopilot computes"),
        ("ap/altitude-setpoint-m", 60.0, "above home"),
        ("ap/airspeed-setpoint-mps", 13.0, ""),
        ("ap/course-setpoint-rad", 0.0, "mode 0"),
        ("ap/orbit-center-north-m", 0.0, ""),
        ("ap/orbit-center-east-m", 0.0, ""),
        ("ap/orbit-radius-m", 50.0, ""),
        ("ap/orbit-direction", 1.0, "+1 clockwise, -1 counter-clockwise seen from above"),
        ("ap/orbit-k", 2.0, "Orbit k_orbit"),
        ("ap/orbit-roll-ff", 1.0, "Orbit roll_ff (0/1)"),
        ("ap/home-lat-deg", 0.0, "NED origin, geodetic (WGS84)"),
        ("ap/home-lon-deg", 0.0, ""),
        ("ap/home-height-m", 0.0, "JSBSim's home height (ZagiFDM's JSBSim frame: 0)"),
        ("ap/surface-norm-rad", SURFACE_NORM_RAD, "1.0 of fcs/elevator-cmd-norm, aileron-cmd-norm in rad"),
        ("ap/wp/count", 2.0, f"waypoints ap/wp/north-m[i], east-m[i], i < count <= {MAX_WAYPOINTS}"),
        ("ap/wp/loop", 0.0, "0/1"),
        ("ap/wp/chi-inf-rad", math.radians(60.0), ""),
        ("ap/wp/k-path", 0.04, ""),
        ("ap/wp/target", 1.0, "index of the waypoint the current leg ends at (Waypoints.target)"),
        ("ap/wp/done", 0.0, ""),
        ("ap/wp/passed-count", 0.0, "waypoints passed so far"),
        ("ap/wp/last-passed", -1.0, "index of the waypoint passed last"),
    ]
    for i in range(MAX_WAYPOINTS):
        props += [(f"ap/wp/north-m[{i}]", 0.0, ""), (f"ap/wp/east-m[{i}]", 0.0 if i != 1 else 100.0, "")]
    props += [
        ("ap/lm/center-north-m", 0.0, "Lawnmower"),
        ("ap/lm/center-east-m", 0.0, ""),
        ("ap/lm/length-m", 300.0, "along the line course"),
        ("ap/lm/width-m", 200.0, "across it"),
        ("ap/lm/spacing-m", 50.0, ""),
        ("ap/lm/course-rad", 0.0, "line course, clockwise from north"),
        ("ap/lm/run-out-m", 80.0, ""),
        ("ap/lm/repeat", 1.0, "0/1"),
        ("ap/lm/chi-inf-rad", math.radians(60.0), ""),
        ("ap/lm/k-path", 0.04, ""),
        ("ap/lm/line", 0.0, "index into the sweep order (Lawnmower.line)"),
        ("ap/lm/sweep", 0.0, "completed passes (Lawnmower.sweep)"),
        ("ap/lm/done", 0.0, ""),
        ("ap/alt/ref-valid", 0.0, "0: the altitude reference starts from the altitude at the next tick"),
        ("ap/roll-cmd-rad", 0.0, "output: roll command (also the slew limit's previous value)"),
        ("ap/pitch-cmd-rad", 0.0, "output: pitch command"),
        ("ap/altitude-ref-m", 0.0, "output: rate-limited altitude reference"),
        ("ap/course-cmd-rad", 0.0, "output: guidance course command"),
        ("ap/roll-ff-rad", 0.0, "output: guidance roll feed-forward"),
        ("ap/elevator-cmd-norm", 0.0, "output, held between ticks"),
        ("ap/aileron-cmd-norm", 0.0, ""),
        ("ap/throttle-cmd-norm", 0.0, ""),
    ]
    for pre in ("ap/course", "ap/roll", "ap/alt", "ap/speed"):
        props.append((f"{pre}/integral", 0.0, ""))
    props += default_parameters()

    clock = Channel(
        "ap_clock",
        "ap/engaged",
        "every frame while engaged: the autopilot tick, every ap/decimation-th "
        "frame from the first engaged one (disengaging leaves the tick flags as they were: "
        "JSBSimAutopilotAircraft.disengage clears them)",
    )
    clock.fn("ap/tick", eq("ap/frame", 0.0))
    clock.fn("ap/frame", ifthen(ge(add("ap/frame", 1.0), "ap/decimation"), 0.0, add("ap/frame", 1.0)))
    for name, m in (("course", 0), ("orbit", 1), ("wp", 2), ("lm", 3)):
        clock.fn(f"ap/tick-{name}", and_("ap/tick", eq("ap/mode", float(m))))

    cap = Channel(
        "ap_trim_capture", "ap/capture-trim", "the trim as ZagiFDM takes it: (elevator + pitch trim) norm in rad, throttle, pitch"
    )
    cap.fn("ap/trim/elevator-rad", mul(add("fcs/elevator-cmd-norm", "fcs/pitch-trim-cmd-norm"), "ap/surface-norm-rad"))
    cap.fn("ap/trim/throttle", p("fcs/throttle-cmd-norm"))
    cap.fn("ap/trim/pitch-rad", p("attitude/theta-rad"))
    cap.fn("ap/trim/capture-done", v(0.0), outputs=["ap/capture-trim"])
    return system(
        "zagi_ap_setup",
        """
  Zagi XML autopilot, part 1 of 4: parameters (defaults = AutopilotGains()), the 50 Hz clock, trim capture.
  Loaded first by zagi.xml; with ap/engaged = 0 nothing here reaches the aircraft.""",
        props,
        [clock, cap],
    )


def guidance_file() -> str:
    N, E = "ap/s/north-m", "ap/s/east-m"
    course = Channel("ap_course_hold", "ap/tick-course", "mode 0: hold ap/course-setpoint-rad")
    course.fn("ap/course-hold/chi", p("ap/course-setpoint-rad"), outputs=["ap/course-cmd-rad"])
    course.fn("ap/course-hold/phi-ff", v(0.0), outputs=["ap/roll-ff-rad"])

    orb = Channel("ap_orbit", "ap/tick-orbit", "mode 1: Orbit.command")
    o = "ap/orbit"
    orb.fn(f"{o}/dn", sub(N, "ap/orbit-center-north-m"))
    orb.fn(f"{o}/de", sub(E, "ap/orbit-center-east-m"))
    orb.fn(f"{o}/d", op("sqrt", add(mul(f"{o}/dn", f"{o}/dn"), mul(f"{o}/de", f"{o}/de"))))
    orb.fn(f"{o}/gamma", op("atan2", f"{o}/de", f"{o}/dn"))
    orb.fn(
        f"{o}/chi-raw",
        add(
            f"{o}/gamma",
            mul(
                "ap/orbit-direction",
                add(0.5 * math.pi, op("atan", div(mul("ap/orbit-k", sub(f"{o}/d", "ap/orbit-radius-m")), "ap/orbit-radius-m"))),
            ),
        ),
        comment="chi_c = gamma + lambda (pi/2 + atan(k (d - rho) / rho))",
    )
    orb.fn(f"{o}/weight", pymax(0.0, sub(1.0, div(op("abs", sub(f"{o}/d", "ap/orbit-radius-m")), mul(0.5, "ap/orbit-radius-m")))))
    orb.fn(f"{o}/vg", op("sqrt", add(mul("ap/s/vn-mps", "ap/s/vn-mps"), mul("ap/s/ve-mps", "ap/s/ve-mps"))))
    orb.wrap(f"{o}/yaw", "ap/s/psi-rad", comment="state.yaw_rad = wrap_pi(psi)")
    orb.wrap(f"{o}/crab-angle", sub("ap/s/course-rad", f"{o}/yaw"))
    orb.fn(f"{o}/crab", op("cos", f"{o}/crab-angle"))
    orb.fn(
        f"{o}/phi-ff",
        ifthen(
            and_("ap/orbit-roll-ff", gt(f"{o}/weight", 0.0)),
            mul(
                f"{o}/weight",
                "ap/orbit-direction",
                op("atan", div(mul(f"{o}/vg", f"{o}/vg"), mul(GRAVITY_MPS2, "ap/orbit-radius-m", pymax(f"{o}/crab", 0.5)))),
            ),
            0.0,
        ),
        outputs=["ap/roll-ff-rad"],
        comment="coordinated-turn feed-forward near the circle",
    )
    orb.wrap(f"{o}/chi", f"{o}/chi-raw")
    orb.fn(f"{o}/chi-out", p(f"{o}/chi"), outputs=["ap/course-cmd-rad"])

    wp = Channel("ap_waypoints", "ap/tick-wp", "mode 2: Waypoints.command (half-plane switching)")
    w = "ap/wp"

    def pick(idx: str, axis: str) -> str:
        return op("switch", idx, *[f"{w}/{axis}[{i}]" for i in range(MAX_WAYPOINTS)])

    def leg(pre: str, ia: str, ib: str) -> None:
        """unit vector from waypoint ia to ib: (b - a) / |b - a|"""
        wp.fn(f"{pre}/dn", sub(pick(ib, "north-m"), pick(ia, "north-m")))
        wp.fn(f"{pre}/de", sub(pick(ib, "east-m"), pick(ia, "east-m")))
        wp.fn(f"{pre}/len", op("sqrt", add(mul(f"{pre}/dn", f"{pre}/dn"), mul(f"{pre}/de", f"{pre}/de"))))
        wp.fn(f"{pre}/qn", div(f"{pre}/dn", f"{pre}/len"))
        wp.fn(f"{pre}/qe", div(f"{pre}/de", f"{pre}/len"))

    wp.fn(f"{w}/ia", op("fmod", sub(f"{w}/target", 1.0), f"{w}/count"))
    wp.fn(f"{w}/ib", op("fmod", f"{w}/target", f"{w}/count"))
    wp.fn(f"{w}/ic", op("fmod", add(f"{w}/target", 1.0), f"{w}/count"))
    wp.fn(f"{w}/has-next", or_(f"{w}/loop", lt(f"{w}/target", sub(f"{w}/count", 1.0))))
    leg(f"{w}/in", f"{w}/ia", f"{w}/ib")
    leg(f"{w}/out", f"{w}/ib", f"{w}/ic")
    wp.fn(f"{w}/bis-n", add(f"{w}/in/qn", f"{w}/out/qn"))
    wp.fn(f"{w}/bis-e", add(f"{w}/in/qe", f"{w}/out/qe"))
    wp.fn(f"{w}/bis-len", op("sqrt", add(mul(f"{w}/bis-n", f"{w}/bis-n"), mul(f"{w}/bis-e", f"{w}/bis-e"))))
    use_bis = and_(f"{w}/has-next", gt(f"{w}/bis-len", 1e-9))
    wp.fn(
        f"{w}/nn",
        ifthen(use_bis, div(f"{w}/bis-n", f"{w}/bis-len"), f"{w}/in/qn"),
        comment="half-plane normal: the bisector of the legs (q_in at the last waypoint)",
    )
    wp.fn(f"{w}/ne", ifthen(use_bis, div(f"{w}/bis-e", f"{w}/bis-len"), f"{w}/in/qe"))
    wp.fn(f"{w}/side", add(mul(sub(N, pick(f"{w}/ib", "north-m")), f"{w}/nn"), mul(sub(E, pick(f"{w}/ib", "east-m")), f"{w}/ne")))
    wp.fn(f"{w}/passed", and_(not_(f"{w}/done"), ge(f"{w}/side", 0.0)))
    wp.fn(f"{w}/passed-count", add(f"{w}/passed-count", f"{w}/passed"))
    wp.fn(f"{w}/last-passed", ifthen(f"{w}/passed", f"{w}/ib", f"{w}/last-passed"))
    wp.fn(f"{w}/done", or_(f"{w}/done", and_(f"{w}/passed", not_(f"{w}/has-next"))))
    wp.fn(f"{w}/target", add(f"{w}/target", and_(f"{w}/passed", f"{w}/has-next")))
    wp.note("the leg flown now (after a switch: the next one)")
    wp.fn(f"{w}/ja", op("fmod", sub(f"{w}/target", 1.0), f"{w}/count"))
    wp.fn(f"{w}/jb", op("fmod", f"{w}/target", f"{w}/count"))
    leg(f"{w}/leg", f"{w}/ja", f"{w}/jb")
    wp.fn(f"{w}/leg-an", pick(f"{w}/ja", "north-m"))
    wp.fn(f"{w}/leg-ae", pick(f"{w}/ja", "east-m"))
    wp.fn(f"{w}/leg-course", op("atan2", f"{w}/leg/qe", f"{w}/leg/qn"))
    line(wp, w, f"{w}/leg-an", f"{w}/leg-ae", f"{w}/leg-course", wrap=False)

    lm = Channel("ap_lawnmower", "ap/tick-lm", "mode 3: Lawnmower.command (back-and-forth search lines)")
    m = "ap/lm"
    lm.fn(f"{m}/n-lines", pymax(1.0, op("ceil", sub(div(f"{m}/width-m", f"{m}/spacing-m"), 1e-9))))
    lm.fn(f"{m}/sin-lc", op("sin", f"{m}/course-rad"))
    lm.fn(f"{m}/cos-lc", op("cos", f"{m}/course-rad"))

    def geometry(pre: str, k: str) -> None:
        """Lawnmower._line_geometry(k): origin (on, oe), course, end"""
        n = f"{m}/n-lines"
        lm.fn(f"{pre}/m", ifthen(eq(n, 1.0), 0.0, op("fmod", k, mul(2.0, sub(n, 1.0)))))
        lm.fn(f"{pre}/idx", ifthen(lt(f"{pre}/m", n), f"{pre}/m", sub(mul(2.0, sub(n, 1.0)), f"{pre}/m")))
        lm.fn(f"{pre}/offset", mul(sub(f"{pre}/idx", div(sub(n, 1.0), 2.0)), f"{m}/spacing-m"))
        lm.fn(f"{pre}/on", add(f"{m}/center-north-m", mul(f"{pre}/offset", neg(f"{m}/sin-lc"))))
        lm.fn(f"{pre}/oe", add(f"{m}/center-east-m", mul(f"{pre}/offset", f"{m}/cos-lc")))
        lm.fn(f"{pre}/course", ifthen(eq(op("fmod", k, 2.0), 0.0), f"{m}/course-rad", add(f"{m}/course-rad", PI)))

    geometry(f"{m}/cur", f"{m}/line")
    lm.fn(f"{m}/end", add(mul(0.5, f"{m}/length-m"), f"{m}/run-out-m"))
    lm.fn(
        f"{m}/along",
        add(mul(sub(N, f"{m}/cur/on"), op("cos", f"{m}/cur/course")), mul(sub(E, f"{m}/cur/oe"), op("sin", f"{m}/cur/course"))),
    )
    lm.fn(f"{m}/at-end", and_(ge(f"{m}/along", f"{m}/end"), not_(f"{m}/done")))
    lm.fn(f"{m}/can-advance", or_(f"{m}/repeat", lt(f"{m}/line", sub(f"{m}/n-lines", 1.0))))
    lm.fn(f"{m}/advance", and_(f"{m}/at-end", f"{m}/can-advance"))
    lm.fn(f"{m}/done", or_(f"{m}/done", and_(f"{m}/at-end", not_(f"{m}/can-advance"))))
    lm.fn(f"{m}/line", add(f"{m}/line", f"{m}/advance"))
    lm.fn(f"{m}/sweep", add(f"{m}/sweep", and_(f"{m}/advance", eq(op("fmod", f"{m}/line", pymax(1.0, sub(f"{m}/n-lines", 1.0))), 0.0))))
    geometry(f"{m}/new", f"{m}/line")
    line(lm, m, f"{m}/new/on", f"{m}/new/oe", f"{m}/new/course", wrap=True)
    return system(
        "zagi_ap_guidance",
        """
  Zagi XML autopilot, part 2 of 4: guidance (course hold, orbit vector field, waypoints, lawnmower),
  each channel running on the autopilot tick of its mode; writes ap/course-cmd-rad and ap/roll-ff-rad.""",
        [],
        [course, orb, wp, lm],
    )


def line(ch: Channel, pre: str, on: str, oe: str, course: str, *, wrap: bool) -> None:
    """line_course_rad: chi = course - chi_inf (2/pi) atan(k_path e_py), e_py = -s (n - on) + c (e - oe)."""
    ch.fn(f"{pre}/line-s", op("sin", course))
    ch.fn(f"{pre}/line-c", op("cos", course))
    ch.fn(
        f"{pre}/e-py",
        add(mul(neg(f"{pre}/line-s"), sub("ap/s/north-m", on)), mul(f"{pre}/line-c", sub("ap/s/east-m", oe))),
        comment="cross-track error, + right of the line",
    )
    chi = sub(course, mul(f"{pre}/chi-inf-rad", 2.0 / math.pi, op("atan", mul(f"{pre}/k-path", f"{pre}/e-py"))))
    if wrap:
        ch.fn(f"{pre}/chi-raw", chi)
        ch.wrap(f"{pre}/chi", f"{pre}/chi-raw")
        ch.fn(f"{pre}/chi-out", p(f"{pre}/chi"), outputs=["ap/course-cmd-rad"])
    else:
        ch.fn(f"{pre}/chi", chi, outputs=["ap/course-cmd-rad"])
    ch.fn(f"{pre}/phi-ff", v(0.0), outputs=["ap/roll-ff-rad"])


def loops_file() -> str:
    ch = Channel(
        "ap_loops",
        "ap/tick",
        "Autopilot.compute, on the tick, from the state sampled at the end of the "
        "previous frame (ap/s/*) and the airspeed of the previous frame's Auxiliary (velocities/vt-fps)",
    )
    g = "ap/gain"
    ch.fn("ap/airspeed-mps", mul("velocities/vt-fps", FT_M), comment="state.airspeed_mps")
    ch.note("lateral: course -> roll command (slew-limited) -> aileron")
    ch.wrap("ap/course/err", sub("ap/course-cmd-rad", "ap/s/course-rad"))
    ch.pi_loop("ap/course", f"{g}/course", "ap/course/err", "ap/roll-ff-rad")
    ch.fn("ap/course/slew-lo", sub("ap/roll-cmd-rad", f"{g}/roll-step-rad"))
    ch.fn("ap/course/slew-hi", add("ap/roll-cmd-rad", f"{g}/roll-step-rad"))
    ch.fn("ap/roll-cmd-rad", sat("ap/course/out", "ap/course/slew-lo", "ap/course/slew-hi"))
    ch.fn("ap/roll/err", sub("ap/roll-cmd-rad", "ap/s/phi-rad"))
    ch.fn("ap/roll/d-term", mul(f"{g}/kd-roll", "ap/s/p-rps"))
    ch.pi_loop("ap/roll", f"{g}/roll", "ap/roll/err", 0.0, "ap/roll/d-term", out_name="ap/aileron-cmd-rad")
    ch.note("longitudinal: rate-limited altitude reference -> pitch command -> elevator")
    ch.fn("ap/alt/href0", ifthen("ap/alt/ref-valid", "ap/altitude-ref-m", "ap/s/altitude-m"))
    ch.fn("ap/alt/dh-raw", sub("ap/altitude-setpoint-m", "ap/alt/href0"))
    ch.fn("ap/alt/dh", sat("ap/alt/dh-raw", f"{g}/dh-lo-m", f"{g}/dh-hi-m"))
    ch.fn("ap/altitude-ref-m", add("ap/alt/href0", "ap/alt/dh"))
    ch.fn("ap/alt/ref-set", v(1.0), outputs=["ap/alt/ref-valid"])
    ch.fn("ap/alt/gamma-arg", div(div("ap/alt/dh", "ap/dt-s"), pymax("ap/airspeed-mps", 5.0)))
    ch.fn("ap/alt/gamma-ff", op("asin", sat("ap/alt/gamma-arg", -0.5, 0.5)), comment="flight-path angle of the reference's climb rate")
    ch.fn("ap/alt/err", sub("ap/altitude-ref-m", "ap/s/altitude-m"))
    ch.fn("ap/alt/bias", add("ap/trim/pitch-rad", "ap/alt/gamma-ff"))
    ch.pi_loop("ap/alt", f"{g}/altitude", "ap/alt/err", "ap/alt/bias", out_name="ap/pitch-cmd-rad")
    ch.fn("ap/pitch/theta-dot", sub(mul("ap/s/q-rps", op("cos", "ap/s/phi-rad")), mul("ap/s/r-rps", op("sin", "ap/s/phi-rad"))))
    ch.fn(
        "ap/pitch/elevator-raw",
        add(
            sub("ap/trim/elevator-rad", mul(f"{g}/kp-pitch", sub("ap/pitch-cmd-rad", "ap/s/theta-rad"))),
            mul(f"{g}/kd-pitch", "ap/pitch/theta-dot"),
        ),
        comment="elevator + is nose down: a nose-up pitch error needs negative elevator",
    )
    ch.fn("ap/elevator-cmd-rad", sat("ap/pitch/elevator-raw", f"{g}/elevator-lo-rad", f"{g}/elevator-hi-rad"))
    ch.fn("ap/speed/err", sub("ap/airspeed-setpoint-mps", "ap/airspeed-mps"))
    ch.pi_loop("ap/speed", f"{g}/airspeed", "ap/speed/err", "ap/trim/throttle")
    ch.note("outputs as ZagiFDM applies ControlInputs: rad / surface norm, throttle clamped to 0..1")
    ch.fn("ap/elevator-cmd-norm", div("ap/elevator-cmd-rad", "ap/surface-norm-rad"))
    ch.fn("ap/aileron-cmd-norm", div("ap/aileron-cmd-rad", "ap/surface-norm-rad"))
    ch.fn("ap/throttle-cmd-norm", p("ap/speed/out"), clip=(0.0, 1.0))

    thr = Channel(
        "ap_throttle",
        "ap/engaged",
        "every frame while engaged: FGFCS copied fcs/throttle-cmd-norm into "
        "fcs/throttle-pos-norm before the channels ran; the autopilot's held throttle replaces it "
        "before Systems/propulsion.xml reads it",
    )
    thr.fn("ap/throttle-pos-out", p("ap/throttle-cmd-norm"), outputs=["fcs/throttle-pos-norm"])
    return system(
        "zagi_ap_loops",
        """
  Zagi XML autopilot, part 3 of 4: the Kestrel-style loops of sim/vehicle/autopilot.py (roll, course,
  altitude with its rate-limited reference and gamma feed-forward, pitch, airspeed), on the tick.
  zagi.xml's flight_control switches fcs/zagi/elevator-in-norm / aileron-in-norm to ap/*-cmd-norm
  while ap/engaged = 1.""",
        [],
        [ch, thr],
    )


def sample_file() -> str:
    home = Channel("ap_home", "ap/sampling", "the home point's ECEF origin and NED rotation (LocalFrame.__init__)")
    h = "ap/home"
    home.fn(f"{h}/lat-rad", mul("ap/home-lat-deg", math.pi / 180.0), comment="math.radians")
    home.fn(f"{h}/lon-rad", mul("ap/home-lon-deg", math.pi / 180.0))
    for fn_, a in (("sin", "lat"), ("cos", "lat"), ("sin", "lon"), ("cos", "lon")):
        home.fn(f"{h}/{fn_}-{a}", op(fn_, f"{h}/{a}-rad"))
    sl, cl, so, co = f"{h}/sin-lat", f"{h}/cos-lat", f"{h}/sin-lon", f"{h}/cos-lon"
    home.fn(f"{h}/n", div(_WGS84_A_M, op("sqrt", sub(1.0, mul(_WGS84_E2, sl, sl)))))
    home.fn(f"{h}/o0", mul(add(f"{h}/n", "ap/home-height-m"), cl, co))
    home.fn(f"{h}/o1", mul(add(f"{h}/n", "ap/home-height-m"), cl, so))
    home.fn(f"{h}/o2", mul(add(mul(f"{h}/n", 1.0 - _WGS84_E2), "ap/home-height-m"), sl))
    rot = {
        "r00": mul(neg(sl), co),
        "r01": mul(neg(sl), so),
        "r02": p(cl),
        "r10": neg(so),
        "r11": p(co),
        "r20": mul(neg(cl), co),
        "r21": mul(neg(cl), so),
        "r22": neg(sl),
    }
    for k, e in rot.items():
        home.fn(f"{h}/{k}", e)

    s = Channel(
        "ap_sample",
        "ap/sampling",
        "the state the next tick uses, as ZagiFDM builds it after run(): "
        "sampled here, after Propagate, and read in the next frame before Propagate has moved on "
        "(the autopilot of frame k sees the state of frame k-1, as Python's does)",
    )
    lat, lon = "position/lat-geod-rad", "position/long-gc-rad"
    s.fn("ap/s/sin-lat", op("sin", lat))
    s.fn("ap/s/cos-lat", op("cos", lat))
    s.fn("ap/s/n", div(_WGS84_A_M, op("sqrt", sub(1.0, mul(_WGS84_E2, "ap/s/sin-lat", "ap/s/sin-lat")))))
    s.fn("ap/s/h-m", mul("position/geod-alt-ft", FT_M))
    s.fn("ap/s/dx", sub(mul(add("ap/s/n", "ap/s/h-m"), "ap/s/cos-lat", op("cos", lon)), f"{h}/o0"))
    s.fn("ap/s/dy", sub(mul(add("ap/s/n", "ap/s/h-m"), "ap/s/cos-lat", op("sin", lon)), f"{h}/o1"))
    s.fn("ap/s/dz", sub(mul(add(mul("ap/s/n", 1.0 - _WGS84_E2), "ap/s/h-m"), "ap/s/sin-lat"), f"{h}/o2"))
    s.fn("ap/s/north-m", add(mul(f"{h}/r00", "ap/s/dx"), mul(f"{h}/r01", "ap/s/dy"), mul(f"{h}/r02", "ap/s/dz")))
    s.fn("ap/s/east-m", add(mul(f"{h}/r10", "ap/s/dx"), mul(f"{h}/r11", "ap/s/dy")))
    s.fn("ap/s/down-m", add(mul(f"{h}/r20", "ap/s/dx"), mul(f"{h}/r21", "ap/s/dy"), mul(f"{h}/r22", "ap/s/dz")))
    s.fn("ap/s/altitude-m", neg("ap/s/down-m"))
    s.fn("ap/s/vn-mps", mul("velocities/v-north-fps", FT_M))
    s.fn("ap/s/ve-mps", mul("velocities/v-east-fps", FT_M))
    s.fn("ap/s/course-rad", op("atan2", "ap/s/ve-mps", "ap/s/vn-mps"))
    for name, prop in (
        ("phi-rad", "attitude/phi-rad"),
        ("theta-rad", "attitude/theta-rad"),
        ("psi-rad", "attitude/psi-rad"),
        ("p-rps", "velocities/p-rad_sec"),
        ("q-rps", "velocities/q-rad_sec"),
        ("r-rps", "velocities/r-rad_sec"),
    ):
        s.fn(f"ap/s/{name}", p(prop))
    return system(
        "zagi_ap_sample",
        """
  Zagi XML autopilot, part 4 of 4: the home frame and the state sample (LocalFrame.ned_from_geodetic_rad),
  last of the autopilot's systems.""",
        [],
        [home, s],
    )


FILES = {"ap_setup.xml": setup_file, "ap_guidance.xml": guidance_file, "ap_loops.xml": loops_file, "ap_sample.xml": sample_file}


def main(argv: list[str]) -> int:
    check = "--check" in argv
    bad = 0
    OUT.mkdir(exist_ok=True)
    for name, make in FILES.items():
        text = make()
        path = OUT / name
        if check:
            if not path.exists() or path.read_text() != text:
                print(f"{path} is out of date: run python aircraft/zagi/tools/make_autopilot.py")
                bad = 1
        else:
            path.write_text(text)
    return bad


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

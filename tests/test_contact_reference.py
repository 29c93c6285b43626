"""The contact-guide DAE (static rod) against an independent event-driven integration (issue 9 §1).

The reference below is written in this file from the documented equations, without importing any
of ``xh_dae.physics``: from ``xh_dae`` only the parameter-set loader and the model under test
(``DynamicModel(params, guide="contact", rod_modes=0)``) are used. It integrates the crosshead's
vertical motion with SciPy's ``solve_ivp`` (DOP853, rtol 1e-10) as a hybrid system whose modes
are fixed between events and whose events restart the integration.

Where each reference value comes from
-------------------------------------
* **Kinematics** (README "Conventions", ``models/compressor_dae.py`` constraint table): crank
  driven at constant ω = 2π n / 60, θ = ω t; crank pin at (r cos θ, r sin θ); the crosshead pin at
  (x3, y3) closes the loop, ``r sin θ − l sin φ − y3 = 0``, ``x3 = r cos θ + l cos φ``. Differentiating
  twice gives ẍ3 = A(θ, y3, ẏ3) + tan φ · ÿ3 (derived in :func:`_kinematics`).
* **Inertia and forces** (README "The dynamic model", ``compressor_dae.py`` doc): m3 =
  ``reciprocating_mass`` on x3 with the gas force −F_h; m_c = ``crosshead_mass`` (= m3 unless set)
  on y3 with the static rod force −3 E I y3 / L(x3)³ (N = 0), gravity −m_c g, the guide contacts;
  massless conrod: a two-force member, so its force on the crosshead is along the conrod,
  (λx, λy) ∝ (−cos φ, sin φ), i.e. λy = −λx tan φ. Eliminating λx:
  ``(m_c + m3 tan²φ) ÿ3 = F_y − tan φ (m3 A + F_h − F_f)``.
* **Gas force** (README "What it computes", "Dead centres with subsidence", ``physics/gas.py``
  doc): four-phase polytropic cycle; dead centres θ_H = −asin(d/(l+r)), x_H = sqrt((l+r)² − d²),
  θ_C = π − asin(d/(l−r)), x_C = sqrt((l−r)² − d²), computed with the parameter d (not with the
  crosshead's actual y3); head-end travel u = x_H − x3 of the actual x3; expanding half
  θ_H ≤ θ < θ_C (mod 2π): p = max(p_out (S0/(S0+u))^m, p_in); compressing half:
  p = min(p_in ((S+S0)/(S0+u))^m, p_out), S = x_H − x_C. Double-acting: the crank-end chamber
  (travel x3 − x_C, clearance ``crank_end_clearance_length``, phases shifted by π) on the annulus,
  F_h = A (p_he − p_b) − (A − A_rod)(p_ce − p_b); single-acting F_h = A (p − p_b).
* **Rod** (README Eqs 8–10, ``physics/rod.py`` doc): I = π D⁴/64, L = L0 + (x_H − x3),
  L0 = ``rod_length_tdc`` ("tdc") or ``clearance_length`` ("paper").
* **Contacts** (``physics/contact.py`` doc): lower guide at y = −d, upper at −d + c;
  δ_lower = −d − y3, δ_upper = y3 + d − c; F = K δⁿ (1 + χ δ̇/δ̇⁻) clipped at ≥ 0, χ = 8(1−e)/(5e)
  (flores) or 3(1−e²)/4 (lankarani-nikravesh), δ̇⁻ = max(approach speed at the contact start,
  ``contact_min_speed``) — taken here exactly at the contact-start event; friction
  F_f = −μ (F_lower + F_upper) tanh(ẋ3 / 1e-3 m/s) on x3.
* **Initial state** (``compressor_dae.quasi_static_start``): θ = 0, on the guide the quasi-static
  F_n (Eq 13, y3 = −d, no gravity) presses it to, sunk by the static penetration (|F_n|/K)^(1/n),
  ẏ3 = 0. A contact that exists at the start has no approach: the DAE's memory starts at 0, so its
  δ̇⁻ is the floor ``contact_min_speed`` (the same here).
* **Events** (``analysis/contact_events.py`` doc): a contact starts where δ rises through 0 and
  ends where it falls through 0; a lift-off is the last contact end on a guide before the first
  contact start on the other guide (that start is the jump's impact). The force clip (F = 0
  while δ > 0, i.e. 1 + χ δ̇/δ̇⁻ = 0) only changes the force law: it is not a contact event.
  The last revolution is analysed as the DAE's summary does: its events followed by a periodic
  copy, so that a jump whose impact falls after the revolution's end is seen whole.

Restarts (terminal events): contact start and end on either guide, the force clip, the two dead
centres (start of each gas half, located in time) and the valve events, two per chamber and
revolution (the expansion branch reaching p_in, the compression branch reaching p_out, located on
the actual x3) — everywhere the right-hand side is not smooth. Between events every mode (gas
branch of each chamber, contact state of each guide with its δ̇⁻, clipped or not) is fixed.

Targets (issue 9 §1): every lift-off, impact and contact-end angle of the last of 3 revolutions
within 0.005°, the RMS of a_y3 over it within 0.2 % — and, stricter, the RMS of the difference of
the two a_y3 signals (the reference's evaluated on the DAE's output grid) within 0.2 % of it.
The DAE runs at rtol 1e-10 on a 0.01° output grid, so the error of its Hermite location of the
δ = 0 crossings is far below the target.

The DAE's lift-off, landing-impact and all-impact angles are those of its ``summary()``; its
contact-end angles are the contact ends of the same output (``analysis/contact_events.py``, the
code that defines the summary's angles), within the last revolution.

Parameter sets (chosen for different event sequences; 3 revolutions each, all measured):

* ``default``: single-acting, flores e = 0.5; per revolution 4 jumps (upper→lower at 78.6°,
  lower→upper 179.8°, upper→lower 313.3°, lower→upper 341.1°) and 7 impacts (3 bounces, one of
  them a slow re-impact at 6.8 mm/s);
* ``hydrogen``: double-acting (two chambers, four valve events per revolution), 22× the mass,
  a 40× stiffer guide, 0.4 mm clearance: 4 jumps, 7 impacts, with two bounces on the upper guide
  after the 29° jump, so a different order of guides (lower, upper, upper, upper, ...);
* default with d = 0.25 mm, Lankarani–Nikravesh at e = 0.8, gravity 9.81 m/s² and guide
  friction 0.05: the other contact law, a lively contact with long bounce trains (14 impacts per
  revolution, up to 6 in a row on one guide, the approach speed falling from 79 to 12 mm/s along
  a train), the weight on y3 and friction coupling the guide force into the horizontal balance.
  Its differences (≈ 5e-4°, 100× those of the other sets) are the DAE's integration error at
  rtol 1e-10 with the friction law's steep tanh, amplified along the bounce trains. Measured
  while writing this test on the set without gravity: the DAE's largest impact-angle difference
  was 1.1e-4°, 9.7e-6°, 2.6e-6° at rtol 1e-10, 1e-11, 1e-12, while the reference moved by
  1.4e-6° from rtol 1e-10 to 1e-12; without friction the set agrees to 6e-6°.

The force clip happens in none of these steady revolutions (the separations are slower than
δ̇⁻/χ); it does happen in the first revolution of every set, at the lift-off from the starting
contact, whose δ̇⁻ is the 1 mm/s floor. :func:`test_first_revolution_with_force_clip` compares
that revolution's contact starts and ends (not its jumps: the summary's jump pairing assumes a
periodic revolution, which the first is not).
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from xh_dae.analysis.contact_events import contact_events
from xh_dae.models.dynamic import DynamicModel
from xh_dae.parameters import load_parameter_set

CYCLES = 3
POINTS_PER_REV = 36000
ANGLE_TOL_DEG = 0.005
RMS_TOL = 2e-3
FRICTION_SPEED = 1e-3  # [m/s] the documented tanh smoothing speed of the friction law


# ---------------------------------------------------------------------------------------------
# the reference model
# ---------------------------------------------------------------------------------------------
class Reference:
    """Hybrid ODE of the crosshead height y3 with a static rod (module doc)."""

    def __init__(self, p):
        self.r, self.l, self.d = p["crank_radius"], p["conrod_length"], p["subsidence"]
        self.w = p["speed_rpm"] * 2.0 * math.pi / 60.0
        self.m3 = p["reciprocating_mass"]
        self.mc = p["crosshead_mass"]
        self.g = p["gravity"]
        self.c = p["guide_clearance"]
        r, l, d = self.r, self.l, self.d
        self.th_h = -math.asin(d / (l + r))
        self.x_h = math.sqrt((l + r) ** 2 - d * d)
        self.th_c = math.pi - math.asin(d / (l - r))
        self.x_c = math.sqrt((l - r) ** 2 - d * d)
        self.stroke = self.x_h - self.x_c
        self.p_in, self.p_out = p["suction_pressure"], p["discharge_pressure"]
        self.mpoly = p["polytropic_exponent"]
        self.pb = p["back_pressure"]
        self.area = math.pi * p["bore"] ** 2 / 4.0
        self.area_rod = math.pi * p["rod_diameter"] ** 2 / 4.0
        self.double = bool(p["double_acting"])
        self.s0_he = p["clearance_length"]
        self.s0_ce = p["crank_end_clearance_length"]
        self.ei = p["rod_youngs_modulus"] * math.pi * p["rod_diameter"] ** 4 / 64.0
        self.L0 = p["clearance_length"] if p["rod_length_model"] == "paper" else p["rod_length_tdc"]
        self.K, self.n = p["contact_stiffness"], p["contact_exponent"]
        e = p["restitution"]
        if p["contact_law"] == "flores":
            self.chi = 8.0 * (1.0 - e) / (5.0 * e)
        elif p["contact_law"] == "lankarani-nikravesh":
            self.chi = 3.0 * (1.0 - e * e) / 4.0
        else:
            raise ValueError(p["contact_law"])
        self.vmin = p["contact_min_speed"]
        self.mu = p["guide_friction"]
        self.period = 2.0 * math.pi / self.w

    # -- pieces -----------------------------------------------------------------------------
    def _kinematics(self, t, y, yd):
        """θ, sin φ, cos φ, x3, ẋ3 and A with ẍ3 = A + tan φ ÿ3."""
        r, l, w = self.r, self.l, self.w
        th = w * t
        st, ct = math.sin(th), math.cos(th)
        sp = (r * st - y) / l
        cp = math.sqrt(1.0 - sp * sp)
        x3 = r * ct + l * cp
        # y3 = r sin θ − l sin φ  ->  ẏ3 = r ω cos θ − l cos φ φ̇
        phid = (r * w * ct - yd) / (l * cp)
        xd = -r * w * st - l * sp * phid
        # ÿ3 = −r ω² sin θ + l sin φ φ̇² − l cos φ φ̈  ->  l cos φ φ̈ = −r ω² sin θ + l sin φ φ̇² − ÿ3
        # ẍ3 = −r ω² cos θ − l cos φ φ̇² − l sin φ φ̈ = A + tan φ ÿ3
        tp = sp / cp
        a = -r * w * w * ct - l * cp * phid * phid - tp * (-r * w * w * st + l * sp * phid * phid)
        return th, sp, cp, x3, xd, a

    def chamber_values(self, x3):
        """(polytropic expansion, polytropic compression) pressures of each chamber at x3."""
        m = self.mpoly
        u = self.x_h - x3
        out = [(self.p_out * (self.s0_he / (self.s0_he + u)) ** m,
                self.p_in * ((self.stroke + self.s0_he) / (self.s0_he + u)) ** m)]
        if self.double:
            u = x3 - self.x_c
            out.append((self.p_out * (self.s0_ce / (self.s0_ce + u)) ** m,
                        self.p_in * ((self.stroke + self.s0_ce) / (self.s0_ce + u)) ** m))
        return out

    def head_expanding(self, t):
        rel = (self.w * t - self.th_h) % (2.0 * math.pi)
        return rel < (self.th_c - self.th_h)

    def pressure(self, x3, gas):
        """Chamber pressures for the gas mode ``gas`` = ((expanding, polytropic), ...)."""
        ps = []
        for (p_exp, p_cmp), (expanding, poly) in zip(self.chamber_values(x3), gas):
            if expanding:
                ps.append(p_exp if poly else self.p_in)
            else:
                ps.append(p_cmp if poly else self.p_out)
        return ps

    def gas_force(self, x3, gas):
        ps = self.pressure(x3, gas)
        f = self.area * (ps[0] - self.pb)
        if self.double:
            f -= (self.area - self.area_rod) * (ps[1] - self.pb)
        return f

    def contact_force(self, delta, delta_dot, c):
        """Force of one guide in contact mode ``c`` (None: free; (v_ref, clipped))."""
        if c is None or c[1] or delta <= 0.0:
            return 0.0
        return self.K * delta ** self.n * (1.0 + self.chi * delta_dot / c[0])

    def accel(self, t, state, mode):
        """(ÿ3, ẍ3, F_lower, F_upper) in the hybrid mode ``mode`` = (gas, lower, upper)."""
        y, yd = state[0], state[1]
        gas, cl, cu = mode
        th, sp, cp, x3, xd, a = self._kinematics(t, y, yd)
        f_h = self.gas_force(x3, gas)
        length = self.L0 + (self.x_h - x3)
        f_rod = -3.0 * self.ei * y / length ** 3
        dl, du = -self.d - y, y - (-self.d + self.c)
        f_low = self.contact_force(dl, -yd, cl)
        f_up = self.contact_force(du, yd, cu)
        f_f = -self.mu * (f_low + f_up) * math.tanh(xd / FRICTION_SPEED) if self.mu else 0.0
        tp = sp / cp
        f_y = f_rod + f_low - f_up - self.mc * self.g
        ydd = (f_y - tp * (self.m3 * a + f_h - f_f)) / (self.mc + self.m3 * tp * tp)
        return ydd, a + tp * ydd, f_low, f_up

    def rhs(self, t, state, mode):
        return (state[1], self.accel(t, state, mode)[0])

    # -- start ----------------------------------------------------------------------------
    def initial_state(self):
        """Quasi-static start at θ = 0 (module doc)."""
        y = -self.d
        th, sp, cp, x3, xd, a = self._kinematics(0.0, y, 0.0)
        gas = self.gas_mode_at(0.0, x3)
        f_h = self.gas_force(x3, gas)
        f_v = 3.0 * self.ei * self.d / (self.L0 + self.x_h - x3) ** 3
        f_n = (self.m3 * a + f_h) / cp * sp - f_v
        pen = (abs(f_n) / self.K) ** (1.0 / self.n)
        if f_n >= 0:
            return np.array([-self.d - pen, 0.0]), ((self.vmin, False), None)
        return np.array([-self.d + self.c + pen, 0.0]), (None, (self.vmin, False))

    def gas_mode_at(self, t, x3):
        """Gas mode at a half's start or at t = 0 from the max/min formula."""
        he_exp = self.head_expanding(t)
        vals = self.chamber_values(x3)
        mode = []
        for k, (p_exp, p_cmp) in enumerate(vals):
            expanding = he_exp if k == 0 else not he_exp
            poly = p_exp > self.p_in if expanding else p_cmp < self.p_out
            mode.append((expanding, poly))
        return tuple(mode)

    # -- integration ------------------------------------------------------------------------
    def simulate(self, cycles, rtol=1e-10, atol=None):
        """Integrate ``cycles`` revolutions; returns the list of segments and the event log.

        Each segment is (t0, t1, dense solution, mode); each event (t, kind, guide, value).
        """
        atol = np.array([1e-10 * self.c * 1e-1, 1e-10 * self.c * 1e2]) if atol is None else atol
        t_end = cycles * self.period
        y0, (cl, cu) = self.initial_state()
        t = 0.0
        th0, sp, cp, x3, *_ = self._kinematics(0.0, y0[0], 0.0)
        gas = self.gas_mode_at(0.0, x3)
        segments, log = [], []
        # times at which a gas half starts (head-end dead centres θ_H + 2πk, crank-end θ_C + 2πk)
        half_starts = []
        for k in range(cycles + 2):
            for th in (self.th_h, self.th_c):
                tk = (th + 2.0 * math.pi * k) / self.w
                if 0.0 < tk < t_end:
                    half_starts.append(tk)
        half_starts.sort()
        while t < t_end * (1 - 1e-15):
            nxt = [x for x in half_starts if x > t * (1 + 1e-14) + 1e-15]
            t_stop = min([t_end] + nxt)
            mode = (gas, cl, cu)
            events, kinds = [], []

            def add(fun, kind, direction):
                fun.terminal, fun.direction = True, direction
                events.append(fun)
                kinds.append(kind)

            for guide, sign, cmode in (("lower", -1.0, cl), ("upper", 1.0, cu)):
                surf = -self.d if guide == "lower" else -self.d + self.c

                def pen(tt, s, sign=sign, surf=surf):
                    return sign * (s[0] - surf)

                if cmode is None:
                    add(pen, ("start", guide), 1.0)
                else:
                    add(pen, ("end", guide), -1.0)

                    def clip(tt, s, sign=sign, vref=cmode[0]):
                        return 1.0 + self.chi * sign * s[1] / vref

                    add(clip, ("clip", guide), 1.0 if cmode[1] else -1.0)
            for k, (expanding, poly) in enumerate(gas):
                if not poly:
                    continue

                def valve(tt, s, k=k, expanding=expanding):
                    x3 = self._kinematics(tt, s[0], s[1])[3]
                    p_exp, p_cmp = self.chamber_values(x3)[k]
                    return p_exp - self.p_in if expanding else p_cmp - self.p_out

                add(valve, ("valve", k), -1.0 if expanding else 1.0)
            sol = solve_ivp(lambda tt, s, mode=mode: self.rhs(tt, s, mode), (t, t_stop), y0,
                            method="DOP853", rtol=rtol, atol=atol, events=events, dense_output=True,
                            first_step=min(1e-6, t_stop - t), max_step=self.period / 360.0)
            assert sol.status >= 0, sol.message
            t1 = float(sol.t[-1])
            segments.append((t, t1, sol.sol, mode))
            y0 = sol.y[:, -1].copy()
            hit = [i for i, te in enumerate(sol.t_events) if te.size]
            if sol.status == 1:
                # a terminal event: apply the one(s) at t1
                for i in hit:
                    kind = kinds[i]
                    if kind[0] == "start":
                        rate = -y0[1] if kind[1] == "lower" else y0[1]
                        c_new = (max(rate, self.vmin), False)
                        log.append((t1, "start", kind[1], rate))
                        if kind[1] == "lower":
                            cl = c_new
                        else:
                            cu = c_new
                    elif kind[0] == "end":
                        log.append((t1, "end", kind[1], None))
                        if kind[1] == "lower":
                            cl = None
                        else:
                            cu = None
                    elif kind[0] == "clip":
                        log.append((t1, "clip", kind[1], None))
                        if kind[1] == "lower":
                            cl = (cl[0], not cl[1])
                        else:
                            cu = (cu[0], not cu[1])
                    else:
                        log.append((t1, "valve", kind[1], None))
                        g = list(gas)
                        g[kind[1]] = (g[kind[1]][0], False)
                        gas = tuple(g)
            elif t1 < t_end * (1 - 1e-15):
                # a gas half starts: both chambers switch half, polytropic branch again
                x3 = self._kinematics(t1, y0[0], y0[1])[3]
                gas = self.gas_mode_at(t1 * (1 + 1e-13), x3)
                log.append((t1, "half", None, None))
            t = t1
        return segments, log

    def evaluate(self, segments, times):
        """y3, ẏ3, ÿ3 at ``times`` from the segments' dense output (their own modes)."""
        times = np.asarray(times, dtype=float)
        starts = np.array([s[0] for s in segments])
        idx = np.clip(np.searchsorted(starts, times, side="right") - 1, 0, len(segments) - 1)
        out = np.zeros((3, times.size))
        for j, tt in enumerate(times):
            t0, t1, dense, mode = segments[idx[j]]
            s = dense(min(max(tt, t0), t1))
            out[0, j], out[1, j] = s
            out[2, j] = self.accel(tt, s, mode)[0]
        return out


def jumps(events):
    """Lift-off and landing (time, guide) pairs from a sorted list of (time, guide, +1/−1)."""
    lift, land = [], []
    last_end = {"lower": None, "upper": None}
    current = None
    for x, g, k in events:
        if k < 0:
            last_end[g] = x
            current = g
        elif current is not None and g != current and last_end[current] is not None:
            lift.append((last_end[current], current))
            land.append((x, g))
            current = g
        else:
            current = g
    return lift, land


def reference_events(log, t_start, period):
    """Angles [deg] of the last revolution [t_start, t_start + period) from the event log."""
    t_end = t_start + period
    ev = [(t, g, 1 if k == "start" else -1) for t, k, g, _ in log
          if k in ("start", "end") and t_start <= t < t_end]
    doubled = ev + [(t + period, g, k) for t, g, k in ev]
    lift, land = jumps(doubled)
    keep = [i for i, (t, _) in enumerate(lift) if t < t_end]
    w = 2.0 * math.pi / period

    def deg(ts):
        return [math.degrees((w * (t - t_start)) % (2.0 * math.pi)) for t in ts]

    return {
        "liftoff": deg([lift[i][0] for i in keep]), "liftoff_from": [lift[i][1] for i in keep],
        "impact": deg([land[i][0] for i in keep]), "impact_on": [land[i][1] for i in keep],
        "all_impacts": deg([t for t, g, k in ev if k > 0]),
        "impact_guides": [g for t, g, k in ev if k > 0],
        "ends": deg([t for t, g, k in ev if k < 0]), "end_guides": [g for t, g, k in ev if k < 0],
    }


# ---------------------------------------------------------------------------------------------
# the DAE under test
# ---------------------------------------------------------------------------------------------
def dae_events(p, cycles=CYCLES):
    model = DynamicModel(p, guide="contact", rod_modes=0, rtol=1e-10)
    res = model.simulate(cycles=cycles, points_per_rev=POINTS_PER_REV)
    s = res.summary()
    sol = res.solution
    y3, vy3 = sol.position("y3"), sol.velocity("y3")
    lower, upper = -p["subsidence"], -p["subsidence"] + p["guide_clearance"]
    ev = contact_events(sol.t, y3, vy3, lower, upper).within(sol.t[0], sol.t[-1])
    w = model.omega
    ends = [math.degrees((w * (t - sol.t[0])) % (2 * math.pi)) for t in ev.end_times]
    return {
        "liftoff": s["liftoff_angles_deg"], "liftoff_from": s["liftoff_from"],
        "impact": s["impact_angles_deg"], "impact_on": s["impact_on"],
        "all_impacts": s["all_impact_angles_deg"], "impact_guides": ev.impact_guides,
        "ends": ends, "end_guides": ev.end_guides,
        "t": sol.t, "a_y3": sol.acceleration("y3"), "y3": y3,
    }


def _angle_diff(a, b):
    return (np.asarray(a) - np.asarray(b) + 180.0) % 360.0 - 180.0


def compare(p, cycles=CYCLES):
    """Run both; return the per-kind maximum angle differences [deg], RMS a_y3 relative diff."""
    t0 = time.perf_counter()
    ref = Reference(p)
    segments, log = ref.simulate(cycles)
    t_ref = time.perf_counter() - t0
    re = reference_events(log, (cycles - 1) * ref.period, ref.period)
    t0 = time.perf_counter()
    de = dae_events(p, cycles)
    t_dae = time.perf_counter() - t0
    out = {"ref": re, "dae": de, "log": log, "t_ref": t_ref, "t_dae": t_dae, "diff": {}}
    for kind, guides in (("liftoff", "liftoff_from"), ("impact", "impact_on"),
                         ("all_impacts", "impact_guides"), ("ends", "end_guides")):
        assert len(re[kind]) == len(de[kind]), (kind, re[kind], de[kind])
        assert list(re[guides]) == list(de[guides]), (kind, re[guides], de[guides])
        out["diff"][kind] = _angle_diff(de[kind], re[kind])
    a_ref = ref.evaluate(segments, de["t"])[2]
    rms_ref = float(np.sqrt(np.mean(a_ref ** 2)))
    rms_dae = float(np.sqrt(np.mean(de["a_y3"] ** 2)))
    rms_diff = float(np.sqrt(np.mean((de["a_y3"] - a_ref) ** 2)))
    out["rms"] = (rms_ref, rms_dae, rms_dae / rms_ref - 1.0, rms_diff / rms_ref)
    out["n_clips"] = sum(1 for e in log if e[1] == "clip")
    last = [e for e in log if e[0] >= (cycles - 1) * ref.period]
    out["n_valves_last"] = sum(1 for e in last if e[1] == "valve")
    out["n_halves_last"] = sum(1 for e in last if e[1] == "half")
    return out


CASES = {
    "default": ("default", {}),
    "hydrogen": ("hydrogen", {}),
    "ln_gravity_friction": ("default", {"subsidence": 2.5e-4, "contact_law": "lankarani-nikravesh",
                                        "restitution": 0.8, "gravity": 9.81, "guide_friction": 0.05}),
}


@pytest.mark.parametrize("case", list(CASES))
def test_dae_matches_event_driven_reference(case):
    name, overrides = CASES[case]
    p = load_parameter_set(name).updated(overrides)
    out = compare(p)
    # the reference's own bookkeeping: each chamber opens its two valves once per revolution,
    # and both dead centres are passed
    assert out["n_valves_last"] == (4 if p["double_acting"] else 2), out["n_valves_last"]
    assert out["n_halves_last"] == 2
    # enough events to mean something: at least two jumps and a bounce per revolution
    assert len(out["ref"]["liftoff"]) >= 2
    assert len(out["ref"]["all_impacts"]) > len(out["ref"]["impact"])
    for kind, diff in out["diff"].items():
        worst = float(np.max(np.abs(diff))) if len(diff) else 0.0
        assert worst <= ANGLE_TOL_DEG, (case, kind, worst, out["ref"][kind], out["dae"][kind])
    assert abs(out["rms"][2]) <= RMS_TOL, (case, out["rms"])
    # stricter than the target, and the one that sees the old lagging memory (1.4 % on the
    # default set with the lagging memory, where the RMS values themselves differed by only 0.1 %): the RMS of
    # the difference of the two a_y3 signals on the DAE's output grid, relative to their RMS
    assert out["rms"][3] <= RMS_TOL, (case, out["rms"])


def test_first_revolution_with_force_clip(default_params):
    ref = Reference(default_params)
    segments, log = ref.simulate(1)
    clips = [e for e in log if e[1] == "clip"]
    assert clips, "the lift-off from the starting contact should clip the force"
    re = reference_events(log, 0.0, ref.period)
    de = dae_events(default_params, cycles=1)
    for kind, guides in (("all_impacts", "impact_guides"), ("ends", "end_guides")):
        assert list(re[guides]) == list(de[guides]), (kind, re[guides], de[guides])
        worst = float(np.max(np.abs(_angle_diff(de[kind], re[kind]))))
        assert worst <= ANGLE_TOL_DEG, (kind, worst, re[kind], de[kind])

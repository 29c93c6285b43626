"""Contact events of the crosshead in its guide: impacts, lift-offs and guide-to-guide jumps.

From the crosshead height y3(t) and velocity ẏ3(t) on the output grid, the penetration of each
guide, δ(t), and its rate are known at every output time. A contact *starts* where δ rises
through zero (an impact) and *ends* where it falls through zero. Each crossing is located inside
its grid interval as a zero of the cubic Hermite interpolant of (δ, δ̇) at the interval's ends
(fourth-order accurate; :func:`xh_dae.numerics.crossings.hermite_zeros`, which also finds a
contact shorter than one output step).

A *jump* is a transfer from one guide to the other: the **lift-off** is the last contact end on
the guide being left before the first contact start on the other guide, and that contact start
is the jump's **impact**. Bounces (a contact that ends and starts again on the same guide) count
as impacts but not as jumps. This is what the quasi-static jump angles predict: with stiff
contacts and a small clearance the lift-off angles approach the sign changes of F_n.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..numerics.crossings import hermite_zeros


@dataclass
class ContactEvents:
    """Contact events over an interval (times in s, angles in rad modulo 2π).

    Attributes
    ----------
    impact_times, impact_guides
        Every contact start (``"lower"``/``"upper"``), bounces included.
    end_times, end_guides
        Every contact end.
    liftoff_times, liftoff_guides
        Lift-off of each guide-to-guide jump (the guide left).
    landing_times, landing_guides
        The impact that completes each jump (the guide reached).
    """

    impact_times: np.ndarray
    impact_guides: list
    end_times: np.ndarray
    end_guides: list
    liftoff_times: np.ndarray
    liftoff_guides: list
    landing_times: np.ndarray
    landing_guides: list

    def within(self, t_start: float, t_end: float) -> ContactEvents:
        """The events of one window [t_start, t_end): contact starts and ends inside it, and
        the jumps whose lift-off is inside it (their impact may fall after ``t_end``)."""
        def pick(times, guides):
            keep = (times >= t_start) & (times < t_end)
            return times[keep], [g for g, k in zip(guides, keep) if k]

        it, ig = pick(self.impact_times, self.impact_guides)
        et, eg = pick(self.end_times, self.end_guides)
        keep = (self.liftoff_times >= t_start) & (self.liftoff_times < t_end)
        return ContactEvents(it, ig, et, eg, self.liftoff_times[keep],
                             [g for g, k in zip(self.liftoff_guides, keep) if k],
                             self.landing_times[keep],
                             [g for g, k in zip(self.landing_guides, keep) if k])


def contact_events(t, y3, vy3, lower_surface: float, upper_surface: float) -> ContactEvents:
    """Impacts, contact ends and guide-to-guide jumps (module doc) of a crosshead trajectory.

    Parameters
    ----------
    t, y3, vy3
        Output times [s], crosshead height [m] and vertical velocity [m/s].
    lower_surface, upper_surface
        Heights of the lower (−d) and upper (−d + c) guide surfaces [m].
    """
    y3, vy3 = np.asarray(y3, dtype=float), np.asarray(vy3, dtype=float)
    events = []  # (time, guide, +1 start / -1 end)
    for guide, pen, rate in (("lower", lower_surface - y3, -vy3), ("upper", y3 - upper_surface, vy3)):
        tc, rising, _ = hermite_zeros(t, pen, rate)
        events += [(float(x), guide, 1 if r else -1) for x, r in zip(tc, rising)]
    events.sort()
    starts = [(x, g) for x, g, k in events if k > 0]
    ends = [(x, g) for x, g, k in events if k < 0]
    lift, land = [], []
    last_end = {"lower": None, "upper": None}
    current = None  # guide the crosshead was last in contact with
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
    return ContactEvents(
        np.array([x for x, _ in starts]), [g for _, g in starts],
        np.array([x for x, _ in ends]), [g for _, g in ends],
        np.array([x for x, _ in lift]), [g for _, g in lift],
        np.array([x for x, _ in land]), [g for _, g in land],
    )


def to_crank_angle_deg(times, omega: float, theta0: float = 0.0) -> np.ndarray:
    """Crank angle [deg] in [0, 360) of times [s] at constant speed ``omega``."""
    return np.degrees(np.mod(theta0 + omega * np.asarray(times, dtype=float), 2 * math.pi))

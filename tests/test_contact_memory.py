"""The contact law's approach speed δ̇⁻ is the speed at the start of each contact.

Reference: the approach speed is read off the simulated penetration itself — the rate δ̇ at
the contact-start crossing δ = 0, located on the cubic Hermite interpolant of (δ, δ̇) of a fine
output grid and interpolated linearly in δ̇ (error ~ (Δt)² δ⃛ ≪ 1e-3 δ̇ at 0.01° steps) — and
compared with the memory state once the contact is under way. Target (issue 9): 0.1 %.
"""

import numpy as np
import pytest

from xh_dae.numerics.crossings import hermite_zeros
from xh_dae.models.dynamic import DynamicModel


@pytest.mark.parametrize("overrides", [{}, {"subsidence": 1.0e-4, "restitution": 0.7},
                                       {"gravity": 9.81, "contact_stiffness": 3.0e10}])
def test_memory_is_the_approach_speed_at_contact_start(default_params, overrides):
    p = default_params.updated(overrides)
    model = DynamicModel(p, guide="contact", rod_modes=0, rtol=1e-10)
    sol = model.simulate(cycles=2, points_per_rev=36000).solution
    y3, vy3 = sol.q[:, sol.coordinate_names.index("y3")], sol.v[:, sol.coordinate_names.index("y3")]
    d, c = p["subsidence"], p["guide_clearance"]
    guides = {"lower": (-d - y3, -vy3), "upper": (y3 + d - c, vy3)}
    n_checked = 0
    for name, (delta, delta_dot) in guides.items():
        memory = sol.aux[:, sol.state_names.index(f"v_mem_{name}")]
        times, rising, _ = hermite_zeros(sol.t, delta, delta_dot)
        for t0 in times[rising]:
            approach = np.interp(t0, sol.t, delta_dot)
            k = np.searchsorted(sol.t, t0) + 2  # two output points into the contact
            assert delta[k] > 0
            assert memory[k] == pytest.approx(approach, rel=1e-3), (name, t0)
            n_checked += 1
    assert n_checked >= 4  # every revolution of these machines has at least four impacts

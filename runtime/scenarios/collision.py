"""Chapter 8 scenarios: rest-to-rest motion into a compliant obstacle, without and with reaction."""

from __future__ import annotations

import generated

from ..collision import CollisionReaction, CompliantObstacle, contact_metrics
from ..controllers import matched_state, thesis_tracking
from ..simulate import simulate

REFLEX_POLES = (-22.0, -17.4, -4.6)  # the thesis' (-110, -87, -23) / 5: see _collision below


def _collision(name: str, react: bool) -> dict:
    """The rest-to-rest tracking of Sect. 6.6 with a compliant obstacle where the link is at t = 2.6 s.

    K_I = 1e3 (thesis); obstacle stiffness and Hunt-Crossley damping, k_R, the threshold and the reflex
    poles are [A]. With M = 0.1 kg m^2 (parameters.md) the thesis poles (-110, -87, -23) ask the VSA-II to
    stop a link moving at 1.4 rad/s within about 50 ms, which needs deflections beyond its four-bar stops;
    the poles divided by 5 are feasible. Sampled at 1 kHz with 10 plant substeps.

    The AwAS runs at 10 kHz: at 1 kHz its sampled feedback linearization is 0.65 rad off the reference
    (README). Its transmission (about 150 N m/rad) pushes a soft obstacle aside, so the obstacle is a stiff
    1000 N m/rad surface, and the motors saturate at (5, 0.5) N m [A]; the post-impact stiffness is 50 N m/rad.
    """
    f = generated.load(name)
    tracking = thesis_tracking(f)
    contact_at = float(tracking.references[0](2.6))
    period, substeps, limit = 1e-3, 10, None
    t_final = 5.0
    if name == "vsa2":
        # [A] 10 N m/rad with heavy damping, 25 N m s/rad (a padded surface): the link then retreats 7.8 deg with
        # reaction (Sect. 8.6: about 8); with 1 N m s/rad it rebounds 21.6 deg, with 10, 13.0 deg (k_R 15-50 hardly
        # matters). Without reaction the run lasts 10 s: the link bounces back once and then stays pressed on
        # the obstacle, the tracking still pulling it towards q_d = pi/2 (Sect. 8.6: bounces, stays in contact).
        obstacle, threshold, low = CompliantObstacle(contact_at, 10.0, 25.0), 0.05, 2.0
        t_final = 5.0 if react else 10.0
    elif name == "awas":
        obstacle, threshold, low = CompliantObstacle(contact_at, 1000.0, 100.0), 0.05, 50.0
        period, substeps, limit = 1e-4, 4, (5.0, 0.5)
    else:
        obstacle, threshold, low = CompliantObstacle(contact_at, 1.0, 0.1), 0.01, None
    ctl = CollisionReaction(tracking, K_I=1e3, threshold=threshold, period=period, react=react, k_R=50.0,
                            reflex_poles=REFLEX_POLES, stiffness_low=low)
    r = simulate(f, t_final, matched_state(tracking), ctl, mode="sampled", period=period, substeps=substeps,
                 tau_ext=obstacle, torque_limit=limit)
    r.info["tau_ext"] = obstacle.torque(r.states[:, 0], r.states[:, len(r.state_names) // 2])
    r.info["contact"] = contact_metrics(obstacle, r, ctl.detected_at)
    r.info["threshold"], r.info["obstacle_at"] = threshold, contact_at  # for the figure
    return {"collision": r}


def vsa2_collision() -> dict:
    """VSA-II rest-to-rest with a compliant obstacle midway (contact near 2.6 s), no reaction, 10 s: it bounces
    and stays in contact (Figs. 8.1-8.2)."""
    return _collision("vsa2", react=False)


def vsa2_collision_reaction() -> dict:
    """The same with detection (K_I = 1e3) and reaction: reflex law (8.7), stiffness drop to 2 N m/rad
    (Figs. 8.3-8.5)."""
    return _collision("vsa2", react=True)


def saft_elastic_collision() -> dict:
    """Elastic SAFT, the same motion and a compliant obstacle, no reaction."""
    return _collision("saft_elastic", react=False)


def saft_elastic_collision_reaction() -> dict:
    """Elastic SAFT with detection and the reflex law (8.7)."""
    return _collision("saft_elastic", react=True)


def awas_collision() -> dict:
    """AwAS, the same motion into a stiff surface, no reaction (control at 10 kHz, saturated motors)."""
    return _collision("awas", react=False)


def awas_collision_reaction() -> dict:
    """AwAS with detection (K_I = 1e3), the reflex law (8.7) and a stiffness drop to 50 N m/rad."""
    return _collision("awas", react=True)

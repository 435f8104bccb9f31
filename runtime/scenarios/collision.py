"""Chapter 8 scenarios: rest-to-rest motion into a compliant obstacle, without and with reaction."""

from __future__ import annotations

import numpy as np
from scipy.signal import lsim

import generated

from ..collision import CollisionReaction, CompliantObstacle, contact_metrics, smooth_drop
from ..controllers import matched_state, thesis_tracking
from ..simulate import simulate

REFLEX_POLES = (-22.0, -17.4, -4.6)  # the thesis' (-110, -87, -23) / 5: see _collision below
# [A] VSA-II motor limit (lost): the smallest round value above the collision-free peak, 0.485 N m (tested)
VSA2_MOTOR_LIMIT = 0.5


def _collision(name: str, react: bool, obstacle_vsa2: tuple[float, float] = (10.0, 25.0)) -> dict:
    """The rest-to-rest tracking of Sect. 6.6 with a compliant obstacle where the link is at t = 2.6 s.

    K_I = 1e3 (thesis); obstacle stiffness and Hunt-Crossley damping, k_R, the threshold and the reflex
    poles are [A]. With M = 0.1 kg m^2 (parameters.md) the thesis poles (-110, -87, -23) ask the VSA-II to
    stop a link moving at 1.4 rad/s within about 50 ms, which needs deflections beyond its four-bar stops;
    the poles divided by 5 are feasible. Sampled at 1 kHz with 10 plant substeps.

    The AwAS runs at 10 kHz: at 1 kHz its sampled feedback linearization is 0.65 rad off the reference
    (docs/guide/collision.md). Its transmission (about 150 N m/rad) pushes a soft obstacle aside, so the obstacle is
    a stiff 1000 N m/rad surface, and the motors saturate at (5, 0.5) N m [A]; the post-impact stiffness is 50 N m/rad.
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
        obstacle, threshold, low = CompliantObstacle(contact_at, *obstacle_vsa2), 0.05, 2.0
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
    r.info["contact"].update(_bounces(r.info["tau_ext"], r.inputs, VSA2_MOTOR_LIMIT if name == "vsa2" else None))
    if low is not None:  # a VSA: the references it tracked (sigma_d drawn in the figure) and the stiffness excursion
        r.references, r.reference_names = tracking.reference(r.time), f.module.REFERENCE
        if react and ctl.detected_at is not None:
            after = r.time >= ctl.detected_at
            sigma0 = float(tracking.reference(ctl.detected_at)[5])  # as CollisionReaction drops it
            r.references[after, 5:8] = [smooth_drop(t, ctl.detected_at, sigma0, low, ctl.drop_time)
                                        for t in r.time[after]]
        r.info["contact"].update(stiffness_excursion(f, r, tracking.gains[4:], check=not react and limit is None))
    return {"collision": r}


def _bounces(tau_ext: np.ndarray, inputs: np.ndarray, motor_limit: float | None) -> dict:
    """Contact episodes (impacts), rebounds off the surface (contact lost), whether the run ends in contact, and
    the peak commanded motor torque against the motor limit [A] (the run itself is not saturated)."""
    touching = (np.asarray(tau_ext) != 0).astype(int)
    out = {"impacts": int(np.count_nonzero(np.diff(touching) == 1) + touching[0]),
           "rebounds": int(np.count_nonzero(np.diff(touching) == -1)), "ends_in_contact": bool(touching[-1])}
    if motor_limit is not None:
        peak = np.abs(inputs).max(axis=0)
        out.update(motor_limit_Nm=motor_limit, motor_torque_peak_Nm=[float(v) for v in peak],
                   motor_torque_peak_over_limit=float(peak.max() / motor_limit),
                   samples_beyond_motor_limit=int(np.count_nonzero(np.abs(inputs).max(axis=1) > motor_limit)))
    return out


def stiffness_excursion(f, r, stiffness_gains, check: bool = True) -> dict:
    """|sigma - sigma_d| / sigma_d before the contact, after the impact, while pressed once the reference motion is
    over (t >= 5 s), and at the end; and the check of the explanation: tau_ext, unknown to the controller, enters
    sigma'' through d sigma/d q q'' (Fig. 8.1 footnote), so the error e = sigma_d - sigma obeys the designed loop
    driven by it, e'' + k_s1 e' + k_s0 e = -(d sigma/d q) tau_ext / M; that linear response (from e = 0 at the
    start, exact for the continuous loop) against the run: the largest difference relative to max |e| (check=True:
    the FBL on throughout, no saturation). d sigma/d q vanishes for a symmetric deflection pair phi1 = -phi2."""
    t, sd = r.time, r["sigma_d"]
    e = sd - r["y_sigma"]
    rel = np.abs(e) / sd
    tau = r.info["tau_ext"]
    touching = tau != 0
    start = t >= t[np.flatnonzero(touching)[0]] if touching.any() else np.zeros(len(t), bool)
    pressed = touching & (t >= 5.0)
    out = {"sigma_rel_error_before_contact_max": float(rel[~start].max()),
           "sigma_rel_error_after_impact_max": float(rel[start].max()) if start.any() else None,
           "sigma_rel_error_after_impact_at_s": float(t[start][np.argmax(rel[start])]) if start.any() else None,
           "sigma_rel_error_pressed_max": float(rel[pressed].max()) if pressed.any() else None,
           "sigma_rel_error_final": float(rel[-1])}
    if check:
        dsigma_dq = f.batch("stiffness_gradient", r.states)[:, 0]
        k0, k1 = stiffness_gains
        _, pred, _ = lsim(([1.0], [1.0, k1, k0]), -dsigma_dq * tau / f.module.PARAMS["M"], t)
        out["sigma_error_vs_disturbed_loop_rel"] = float(np.abs(pred - e).max() / np.abs(e).max())
        out["dsigma_dq_in_contact_max"] = float(np.abs(dsigma_dq[touching]).max()) if touching.any() else 0.0
    return out


def vsa2_collision() -> dict:
    """VSA-II rest-to-rest with a compliant obstacle midway (contact near 2.6 s), no reaction, 10 s: it bounces
    and stays in contact (Figs. 8.1-8.2)."""
    return _collision("vsa2", react=False)


def vsa2_collision_bounces() -> dict:
    """Sect. 8.6 without reaction as the thesis describes it: a stiffer, lightly damped obstacle [A] (30 N m/rad,
    3 N m s/rad), same position (contact near 2.6 s), 10 s: the link bounces several times and ends in contact;
    the commanded torques exceed the motor limit [A] 0.5 N m, which the collision-free motion respects."""
    return _collision("vsa2", react=False, obstacle_vsa2=(30.0, 3.0))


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

//! Bounds on what the controller commands: the correction's clamp and joints at the turn nearest
//! the robot's.

use nalgebra::{SVector, Vector3};

/// `v` within `max` (NaN-safe: a non-finite `v` becomes zero, and counts as clamped).
pub(super) fn clamp_vec(v: Vector3<f64>, max: f64) -> (Vector3<f64>, bool) {
    let n = v.norm();
    if !n.is_finite() {
        (Vector3::zeros(), true)
    } else if !(n <= max) {
        (v * (max / n), true)
    } else {
        (v, false)
    }
}

/// `q` with each joint moved by whole turns as near to `near` as the limits allow: the same
/// pose, without a needless turn of a joint that can rotate more than once.
pub(super) fn nearest_turns(
    mut q: SVector<f64, 6>,
    near: &SVector<f64, 6>,
    limits: &[(f64, f64); 6],
) -> SVector<f64, 6> {
    let tau = std::f64::consts::TAU;
    for j in 0..6 {
        let k = ((near[j] - q[j]) / tau).round();
        let moved = q[j] + k * tau;
        let (lo, hi) = limits[j];
        if moved >= lo && moved <= hi {
            q[j] = moved;
        }
    }
    q
}

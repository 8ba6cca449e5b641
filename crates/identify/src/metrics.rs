//! The paper's evaluation index: per axis, the mean over poses of |measured − predicted|.

use nalgebra::Vector6;
use serde::{Deserialize, Serialize};
use truepose_model::pose::pose_error;
use truepose_model::{Kinematics, Measurement, Pose};

/// Per-axis mean absolute error: position in mm, orientation (components of the rotation-error
/// vector about the tracker's x, y, z axes) in degrees. Orientation is `None` for point data.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PerAxis {
    /// Mean |Δx|, |Δy|, |Δz| (mm).
    pub position_mm: [f64; 3],
    /// Mean |Δrx|, |Δry|, |Δrz| (deg); `None` when no pose had an orientation.
    pub orientation_deg: Option<[f64; 3]>,
    /// Poses averaged.
    pub poses: usize,
}

impl PerAxis {
    /// Accumulates 6-DOF errors `[Δp (mm); Δr (rad)]`; `has_rot[i]` says whether entry i has an orientation.
    pub fn from_errors(errors: impl IntoIterator<Item = (Vector6<f64>, bool)>) -> Self {
        let (mut p, mut r, mut n, mut nr) = ([0.0; 3], [0.0; 3], 0usize, 0usize);
        for (e, has_rot) in errors {
            for k in 0..3 {
                p[k] += e[k].abs();
            }
            if has_rot {
                for k in 0..3 {
                    r[k] += e[3 + k].abs().to_degrees();
                }
                nr += 1;
            }
            n += 1;
        }
        let d = n.max(1) as f64;
        Self { position_mm: p.map(|v| v / d), orientation_deg: (nr > 0).then(|| r.map(|v| v / nr as f64)), poses: n }
    }

    /// Errors of `model` against measurements.
    pub fn against_measurements<const N: usize>(model: &Kinematics<N>, data: &[Measurement<N>]) -> Self {
        Self::from_errors(data.iter().map(|m| {
            let pred = model.tracker_from_marker(&m.q);
            let meas = Pose::from_parts(m.position.into(), m.rotation.unwrap_or(pred.rotation));
            (pose_error(&meas, &pred), m.rotation.is_some())
        }))
    }

    /// Errors of `model` against the poses of `truth` (e.g. the noise-free virtual robot).
    pub fn against_model<const N: usize>(
        model: &Kinematics<N>,
        truth: &Kinematics<N>,
        qs: &[nalgebra::SVector<f64, N>],
    ) -> Self {
        Self::from_errors(
            qs.iter().map(|q| (pose_error(&truth.tracker_from_marker(q), &model.tracker_from_marker(q)), true)),
        )
    }

    /// Mean of the three position axes (mm).
    pub fn position_mean_mm(&self) -> f64 {
        self.position_mm.iter().sum::<f64>() / 3.0
    }

    /// Mean of the three orientation axes (deg).
    pub fn orientation_mean_deg(&self) -> Option<f64> {
        self.orientation_deg.map(|r| r.iter().sum::<f64>() / 3.0)
    }
}

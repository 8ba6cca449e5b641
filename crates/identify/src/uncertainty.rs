//! Predicted accuracy of a calibrated model: the pose uncertainty that the parameter covariance
//! implies at a configuration, `Σ_pose = J Σ_θ Jᵀ` with `J` the Jacobian of the point's pose with
//! respect to the estimated parameters.
//!
//! This is the part of the error that comes from the estimation itself (tracker noise propagated
//! through the fit, from the a priori noise figures). It says where the calibrated robot can be
//! trusted — far from the measured poses it grows — but it does not hold what the model does not
//! (compliance, thermal drift, the tracker's own systematic field error).

use nalgebra::{Matrix3, Matrix6, SVector, Vector3, Vector6};
use serde::{Deserialize, Serialize};
use truepose_model::params::ParamId;
use truepose_model::{Kinematics, ParamJacobian, Point, ToolParent};

/// 95 % quantile of a χ² with 3 degrees of freedom (the 95 % ellipsoid).
const CHI2_3_95: f64 = 7.814_727_903_251_178;

/// Predicted uncertainty of one pose (from the estimation alone).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PoseUncertainty {
    /// 1σ along the tracker's x, y, z (mm).
    pub position_axes_mm: [f64; 3],
    /// RMS position error √trace Σ_p (mm): the 1σ figure of the position error's length.
    pub position_mm: f64,
    /// 95 % bound of the position error's length (mm): the largest semi-axis of the 95 % ellipsoid.
    pub position_95_mm: f64,
    /// RMS orientation error √trace Σ_r (deg).
    pub orientation_deg: f64,
    /// 95 % bound of the orientation error (deg), as for position.
    pub orientation_95_deg: f64,
}

/// The estimated parameters and their covariance, ready to propagate.
#[derive(Debug, Clone)]
pub struct Propagator {
    /// Full-vector index of every estimated parameter.
    cols: Vec<usize>,
    /// Covariance (internal units), row-major, `cols.len()²`.
    cov: Vec<f64>,
    ws: ParamJacobian,
}

/// Why a propagator could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum UncertaintyError {
    /// The covariance does not match the parameter list.
    #[error("a covariance of {values} values does not fit {parameters} parameters")]
    Shape {
        /// Values given.
        values: usize,
        /// Parameters given.
        parameters: usize,
    },
    /// A parameter is not one of this robot's.
    #[error("parameter `{0}` is not one of this robot's")]
    Parameter(String),
    /// Not a covariance: non-finite, asymmetric or with a negative variance.
    #[error("the covariance is not symmetric positive semi-definite with finite entries")]
    NotCovariance,
}

impl Propagator {
    /// From the estimated parameters and their covariance (internal units, row-major), for a
    /// robot with `dof` joints.
    pub fn new(dof: usize, estimated: &[ParamId], covariance: &[f64]) -> Result<Self, UncertaintyError> {
        let n = estimated.len();
        if covariance.len() != n * n {
            return Err(UncertaintyError::Shape { values: covariance.len(), parameters: n });
        }
        let cols = estimated
            .iter()
            .map(|p| p.index(dof).ok_or_else(|| UncertaintyError::Parameter(p.to_string())))
            .collect::<Result<Vec<_>, _>>()?;
        for i in 0..n {
            let d = covariance[i * n + i];
            if !(d >= 0.0 && d.is_finite()) {
                return Err(UncertaintyError::NotCovariance);
            }
            for j in 0..i {
                let (a, b) = (covariance[i * n + j], covariance[j * n + i]);
                if !(a.is_finite() && (a - b).abs() <= 1e-9 * (d * covariance[j * n + j]).sqrt().max(f64::MIN_POSITIVE))
                {
                    return Err(UncertaintyError::NotCovariance);
                }
            }
        }
        Ok(Self { cols, cov: covariance.to_vec(), ws: ParamJacobian::new(dof) })
    }

    /// The 6 × 6 covariance of `[position (mm); rotation (rad)]` of `point` at `q`, in the tracker
    /// frame, and the point's pose.
    pub fn pose_covariance<const N: usize>(
        &mut self,
        model: &Kinematics<N>,
        point: Point,
        q: &SVector<f64, N>,
    ) -> Matrix6<f64> {
        let marker = model.jacobian_params(q, &mut self.ws);
        // Columns are [v; ω] of the marker origin; another point moves at v + ω × (p − p_marker).
        let target = model.tracker_from(point, q).translation.vector;
        let lever = target - marker.translation.vector;
        let marker_cols = 6 + 5 * N..12 + 5 * N;
        let tool_on_flange = matches!(model.nominal_frames().tool.0, ToolParent::Flange);
        let n = self.cols.len();
        let j: Vec<Vector6<f64>> = self
            .cols
            .iter()
            .map(|&k| {
                let c = self.ws.cols[k];
                let moves_point = match point {
                    Point::Marker => true,
                    Point::Flange => !marker_cols.contains(&k),
                    Point::Tool => !(tool_on_flange && marker_cols.contains(&k)),
                };
                if !moves_point {
                    return Vector6::zeros();
                }
                let (v, w) = (Vector3::new(c[0], c[1], c[2]), Vector3::new(c[3], c[4], c[5]));
                let v = v + w.cross(&lever);
                Vector6::new(v.x, v.y, v.z, w.x, w.y, w.z)
            })
            .collect();
        let mut s = Matrix6::zeros();
        for a in 0..n {
            for b in 0..n {
                let c = self.cov[a * n + b];
                if c != 0.0 {
                    s += j[a] * j[b].transpose() * c;
                }
            }
        }
        s
    }

    /// The predicted uncertainty of `point` at `q`.
    pub fn at<const N: usize>(&mut self, model: &Kinematics<N>, point: Point, q: &SVector<f64, N>) -> PoseUncertainty {
        let s = self.pose_covariance(model, point, q);
        let sp: Matrix3<f64> = s.fixed_view::<3, 3>(0, 0).into_owned();
        let sr: Matrix3<f64> = s.fixed_view::<3, 3>(3, 3).into_owned();
        let largest = |m: &Matrix3<f64>| m.symmetric_eigenvalues().iter().copied().fold(0.0f64, f64::max);
        PoseUncertainty {
            position_axes_mm: [sp[(0, 0)].max(0.0).sqrt(), sp[(1, 1)].max(0.0).sqrt(), sp[(2, 2)].max(0.0).sqrt()],
            position_mm: sp.trace().max(0.0).sqrt(),
            position_95_mm: (CHI2_3_95 * largest(&sp)).sqrt(),
            orientation_deg: sr.trace().max(0.0).sqrt().to_degrees(),
            orientation_95_deg: (CHI2_3_95 * largest(&sr)).sqrt().to_degrees(),
        }
    }
}

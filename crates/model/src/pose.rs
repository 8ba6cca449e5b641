//! Poses (elements of SE(3)) and the small SO(3) tools the model needs: elementary transforms,
//! the logarithm and its right-Jacobian inverse, and the 6-DOF pose error used as a residual.
//!
//! A pose is nalgebra's [`IsometryMatrix3`]: a rotation matrix and a translation (mm). The matrix
//! form is used because the Jacobians read rotation axes directly from its columns.
//!
//! # Real-time
//! Everything here is allocation-free and branch-light.

use nalgebra::{IsometryMatrix3, Matrix3, Quaternion, Rotation3, Translation3, UnitQuaternion, Vector3, Vector6};

/// A rigid-body motion (SE(3)) with a rotation matrix; translation in millimetres.
pub type Pose = IsometryMatrix3<f64>;

/// Rotation about x by `a` radians.
#[inline]
pub fn rot_x(a: f64) -> Rotation3<f64> {
    let (s, c) = a.sin_cos();
    Rotation3::from_matrix_unchecked(Matrix3::new(1.0, 0.0, 0.0, 0.0, c, -s, 0.0, s, c))
}

/// Rotation about y by `a` radians.
#[inline]
pub fn rot_y(a: f64) -> Rotation3<f64> {
    let (s, c) = a.sin_cos();
    Rotation3::from_matrix_unchecked(Matrix3::new(c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c))
}

/// Rotation about z by `a` radians.
#[inline]
pub fn rot_z(a: f64) -> Rotation3<f64> {
    let (s, c) = a.sin_cos();
    Rotation3::from_matrix_unchecked(Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0))
}

/// The pose `trans(x, y, z)` with identity rotation (mm).
#[inline]
pub fn trans(x: f64, y: f64, z: f64) -> Pose {
    Pose::from_parts(Translation3::new(x, y, z), Rotation3::identity())
}

/// A pose from a position (mm) and a `[w, x, y, z]` quaternion (normalised here; the caller
/// validates a payload before, see the bus validators).
pub fn pose_from_wxyz(position_mm: [f64; 3], wxyz: [f64; 4]) -> Pose {
    let [w, x, y, z] = wxyz;
    let r = UnitQuaternion::new_normalize(Quaternion::new(w, x, y, z));
    Pose::from_parts(Vector3::from(position_mm).into(), r.to_rotation_matrix())
}

/// A pose's rotation as a `[w, x, y, z]` unit quaternion (the bus payloads' and files' order).
pub fn wxyz_of(p: &Pose) -> [f64; 4] {
    let q = UnitQuaternion::from_rotation_matrix(&p.rotation);
    [q.w, q.i, q.j, q.k]
}

/// A pure rotation as a pose.
#[inline]
pub fn from_rot(r: Rotation3<f64>) -> Pose {
    Pose::from_parts(Translation3::identity(), r)
}

/// The six-number error transform of the paper:
/// `rotx(alpha) · roty(beta) · rotz(gamma) · trans(x, y, z)` — rotations first, then the
/// translation in the rotated frame. Arguments in mm and rad.
pub fn error_transform(x: f64, y: f64, z: f64, alpha: f64, beta: f64, gamma: f64) -> Pose {
    let r = rot_x(alpha) * rot_y(beta) * rot_z(gamma);
    Pose::from_parts(Translation3::from(r * Vector3::new(x, y, z)), r)
}

/// Logarithm of SO(3): the rotation vector (axis · angle, rad), angle in `[0, π]`.
///
/// Accurate to rounding for small angles (the angle comes from `atan2(sin, cos)` with the sine
/// read off the skew part, not from `acos` of the trace, which loses half the digits there).
#[inline]
pub fn so3_log(r: &Rotation3<f64>) -> Vector3<f64> {
    let m = r.matrix();
    let v = 0.5 * Vector3::new(m[(2, 1)] - m[(1, 2)], m[(0, 2)] - m[(2, 0)], m[(1, 0)] - m[(0, 1)]);
    let s = v.norm();
    let c = 0.5 * (m.trace() - 1.0);
    let th = s.atan2(c);
    if th < 1e-6 {
        // θ/sin θ = 1 + θ²/6 + O(θ⁴)
        v * (1.0 + th * th / 6.0)
    } else if th < 3.0 {
        v * (th / s)
    } else {
        // Near π the skew part vanishes; the quaternion route is well conditioned there.
        r.scaled_axis()
    }
}

/// Skew-symmetric matrix `[w]×`.
#[inline]
pub fn skew(w: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -w.z, w.y, w.z, 0.0, -w.x, -w.y, w.x, 0.0)
}

/// Inverse of the right Jacobian of SO(3) at the rotation vector `r`:
/// `log(exp(r) · exp(δ)) ≈ r + J_r⁻¹(r) δ` for small `δ` (Chirikjian, vol. 2, eq. 10.86).
pub fn right_jacobian_inv(r: &Vector3<f64>) -> Matrix3<f64> {
    let th2 = r.norm_squared();
    let k = skew(r);
    // Series below 1e-6 rad avoids 0/0; the two branches agree to ~1e-13 there.
    let c = if th2 < 1e-12 {
        1.0 / 12.0 + th2 / 720.0
    } else {
        let th = th2.sqrt();
        1.0 / th2 - (1.0 + th.cos()) / (2.0 * th * th.sin())
    };
    Matrix3::identity() + 0.5 * k + c * (k * k)
}

/// The 6-DOF error of `predicted` against `measured`, both in the same parent frame:
/// `[p_meas − p_pred (mm); log(R_meas · R_predᵀ) (rad)]`, both expressed in the parent frame.
#[inline]
pub fn pose_error(measured: &Pose, predicted: &Pose) -> Vector6<f64> {
    let dp = measured.translation.vector - predicted.translation.vector;
    let dr = so3_log(&(measured.rotation * predicted.rotation.inverse()));
    Vector6::new(dp.x, dp.y, dp.z, dr.x, dr.y, dr.z)
}

/// The running mean of poses given as a position and a quaternion (the tracker's samples): the
/// positions averaged, the quaternions summed with their signs aligned to the running sum and
/// normalised. Accurate for the small spreads of repeated measurements of one pose.
///
/// # Real-time
/// `Copy`, allocation-free.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseMean {
    sum_p: Vector3<f64>,
    sum_q: Quaternion<f64>,
    n: u32,
}

impl Default for PoseMean {
    fn default() -> Self {
        Self { sum_p: Vector3::zeros(), sum_q: Quaternion::new(0.0, 0.0, 0.0, 0.0), n: 0 }
    }
}

impl PoseMean {
    /// Adds a pose: position (mm) and quaternion (any norm, either sign).
    pub fn add(&mut self, p: Vector3<f64>, q: Quaternion<f64>) {
        self.sum_p += p;
        self.sum_q += if self.n > 0 && q.dot(&self.sum_q) < 0.0 { -q } else { q };
        self.n += 1;
    }

    /// Poses added.
    pub fn count(&self) -> u32 {
        self.n
    }

    /// The mean position, once a pose was added.
    pub fn position(&self) -> Option<Vector3<f64>> {
        (self.n > 0).then(|| self.sum_p / f64::from(self.n))
    }

    /// The mean orientation, once a pose was added.
    pub fn orientation(&self) -> Option<UnitQuaternion<f64>> {
        (self.n > 0).then(|| UnitQuaternion::new_normalize(self.sum_q))
    }

    /// The mean pose, once a pose was added.
    pub fn pose(&self) -> Option<Pose> {
        Some(Pose::from_parts(self.position()?.into(), self.orientation()?.to_rotation_matrix()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use nalgebra::Vector3;

    #[test]
    fn elementary_rotations_match_nalgebra() {
        for a in [-2.0, -0.3, 0.0, 0.7, 3.0] {
            assert_relative_eq!(rot_x(a), Rotation3::from_axis_angle(&Vector3::x_axis(), a), epsilon = 1e-15);
            assert_relative_eq!(rot_y(a), Rotation3::from_axis_angle(&Vector3::y_axis(), a), epsilon = 1e-15);
            assert_relative_eq!(rot_z(a), Rotation3::from_axis_angle(&Vector3::z_axis(), a), epsilon = 1e-15);
        }
    }

    #[test]
    fn error_transform_is_rotations_then_translation() {
        let t = error_transform(1.0, 2.0, 3.0, 0.1, -0.2, 0.3);
        let expect = from_rot(rot_x(0.1)) * from_rot(rot_y(-0.2)) * from_rot(rot_z(0.3)) * trans(1.0, 2.0, 3.0);
        assert_relative_eq!(t, expect, epsilon = 1e-14);
    }

    #[test]
    fn right_jacobian_inverse_matches_finite_differences() {
        for r in [Vector3::new(0.3, -0.2, 0.5), Vector3::new(1e-8, 0.0, 2e-8), Vector3::new(0.0, 2.5, 0.1)] {
            let jinv = right_jacobian_inv(&r);
            let base = Rotation3::new(r);
            let h = 1e-6;
            for k in 0..3 {
                let mut d = Vector3::zeros();
                d[k] = h;
                let plus = so3_log(&(base * Rotation3::new(d)));
                let minus = so3_log(&(base * Rotation3::new(-d)));
                let col = (plus - minus) / (2.0 * h);
                assert_relative_eq!(col, jinv.column(k).into_owned(), epsilon = 1e-7);
            }
        }
    }

    proptest::proptest! {
        #[test]
        fn log_inverts_exp(x in -1.8f64..1.8, y in -1.8f64..1.8, z in -1.8f64..1.8, scale in 1e-9f64..1.0) {
            let w = Vector3::new(x, y, z) * scale;
            proptest::prop_assume!(w.norm() < std::f64::consts::PI - 1e-6);
            let back = so3_log(&Rotation3::new(w));
            proptest::prop_assert!((back - w).norm() <= 1e-14 * (1.0 + 1.0 / (std::f64::consts::PI - w.norm())));
        }
    }

    #[test]
    fn pose_error_is_zero_for_equal_poses_and_small_for_near_ones() {
        let a = error_transform(10.0, -5.0, 3.0, 0.4, 0.2, -1.0);
        assert!(pose_error(&a, &a).norm() < 1e-14);
        let b = trans(0.01, 0.0, 0.0) * from_rot(rot_z(1e-4)) * a;
        let e = pose_error(&b, &a);
        assert_relative_eq!(e.fixed_rows::<3>(3).norm(), 1e-4, epsilon = 1e-12);
    }
}

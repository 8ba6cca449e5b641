//! Values a target expression can resolve to before the program runs.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

/// A URScript pose: position (mm) and rotation vector (rad).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UrPose {
    /// x, y, z (mm).
    pub position_mm: [f64; 3],
    /// rx, ry, rz: axis × angle (rad).
    pub rotation_vector: [f64; 3],
}

impl UrPose {
    /// From `p[x, y, z, rx, ry, rz]` as written (metres, radians).
    pub fn from_metres(v: [f64; 6]) -> Self {
        Self { position_mm: [v[0] * 1e3, v[1] * 1e3, v[2] * 1e3], rotation_vector: [v[3], v[4], v[5]] }
    }

    /// As an isometry (mm).
    pub fn isometry(&self) -> Isometry3<f64> {
        let [x, y, z] = self.position_mm;
        Isometry3::from_parts(
            Translation3::new(x, y, z),
            UnitQuaternion::from_scaled_axis(Vector3::from(self.rotation_vector)),
        )
    }

    /// From an isometry (mm). The rotation vector's angle is in [0, π] (robust near π: it comes
    /// from the quaternion, not from the trace).
    pub fn from_isometry(p: &Isometry3<f64>) -> Self {
        let t = p.translation.vector;
        Self { position_mm: [t.x, t.y, t.z], rotation_vector: p.rotation.scaled_axis().into() }
    }

    /// `pose_trans(self, b)`: `self · b`.
    pub fn trans(&self, b: &UrPose) -> UrPose {
        Self::from_isometry(&(self.isometry() * b.isometry()))
    }

    /// `pose_inv(self)`.
    pub fn inv(&self) -> UrPose {
        Self::from_isometry(&self.isometry().inverse())
    }

    /// `pose_add(self, b)`: positions added, rotations composed (`R_a · R_b`).
    pub fn add(&self, b: &UrPose) -> UrPose {
        let (a, bb) = (self.isometry(), b.isometry());
        let t = a.translation.vector + bb.translation.vector;
        Self::from_isometry(&Isometry3::from_parts(Translation3::from(t), a.rotation * bb.rotation))
    }

    /// The identity (the flange as TCP).
    pub const IDENTITY: UrPose = UrPose { position_mm: [0.0; 3], rotation_vector: [0.0; 3] };
}

/// A value known before the program runs.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    /// A number.
    Num(f64),
    /// A pose.
    Pose(UrPose),
    /// Six joint angles (rad).
    Joints([f64; 6]),
    /// A list of numbers of another length.
    List(Vec<f64>),
    /// A string or a boolean: known, not a target.
    Other,
}

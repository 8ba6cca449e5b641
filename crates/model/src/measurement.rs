//! One calibration measurement: the joint readings and what the tracker saw of the marker.

use crate::pose::Pose;
use nalgebra::{Rotation3, SVector, Vector3};

/// Joint readings and the marker observed in the tracker frame (mm, rad).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measurement<const N: usize> {
    /// Joint angles (rad).
    pub q: SVector<f64, N>,
    /// Marker origin in the tracker frame (mm).
    pub position: Vector3<f64>,
    /// Marker orientation in the tracker frame; `None` for a position-only (3-DOF point) marker.
    pub rotation: Option<Rotation3<f64>>,
}

impl<const N: usize> Measurement<N> {
    /// A full 6-DOF measurement.
    pub fn pose(q: SVector<f64, N>, tracker_from_marker: &Pose) -> Self {
        Self { q, position: tracker_from_marker.translation.vector, rotation: Some(tracker_from_marker.rotation) }
    }

    /// A position-only measurement.
    pub fn position(q: SVector<f64, N>, position: Vector3<f64>) -> Self {
        Self { q, position, rotation: None }
    }

    /// Number of scalar equations this measurement gives (6 or 3).
    pub fn equations(&self) -> usize {
        if self.rotation.is_some() { 6 } else { 3 }
    }
}

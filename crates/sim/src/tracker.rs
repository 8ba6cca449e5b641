//! The online tracker of the virtual cell (`tracker-sim`, the ISO 9283 run): what it sees of a
//! marker (its systematic field, its noise by distance and angle, occlusion by the marker's
//! angle), its timing (rate, latency and its jitter, occluded and dropped frames, its clock) and
//! the accuracy floor those imply for a measurement averaged over some samples.

use crate::clock::TrackerClock;
use crate::field::TrackerField;
use crate::{TrackerNoise, facing_cos};
use nalgebra::{UnitQuaternion, Vector3};
use rand::Rng;
use serde::Serialize;

/// The simulated tracker of the online cell.
#[derive(Debug, Clone, PartialEq)]
pub struct TrackerSpec {
    /// Sample rate (Hz).
    pub rate_hz: f64,
    /// Exposure-to-publish latency (ms).
    pub latency_ms: f64,
    /// Latency jitter: a uniform extra delay in [0, this] per sample (ms).
    pub latency_jitter_ms: f64,
    /// Probability of an occluded sample (published, marked invalid).
    pub dropout: f64,
    /// Probability of a dropped frame (never published).
    pub frame_drop: f64,
    /// The marker is occluded when its visible direction is further than this from the line to
    /// the tracker (deg; 180: never).
    pub occlusion_angle_deg: f64,
    /// The marker's visible direction in its own frame (unit).
    pub marker_normal: Vector3<f64>,
    /// Per-sample noise: position by distance and angle, orientation.
    pub noise: TrackerNoise,
    /// Systematic volumetric error.
    pub field: TrackerField,
    /// The tracker's clock against the robot's.
    pub clock: TrackerClock,
    /// The accuracy the tracker's maker states (3-D, mm), as the preset cites it.
    pub stated_accuracy_mm: Option<f64>,
}

/// The accuracy floor of a measurement: what the tracker's systematic error and noise leave.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Floor {
    /// The field's share: its position RMS and its orientation RMS over the lever (mm, 3-D RMS).
    pub field_mm: f64,
    /// The noise's share after averaging (mm, 3-D RMS).
    pub noise_mm: f64,
    /// Both (mm, 3-D RMS).
    pub total_mm: f64,
    /// Samples averaged.
    pub samples: usize,
}

impl Floor {
    /// `floor 0.031 mm (tracker field 0.030, noise 0.004 over 100 samples)`.
    pub fn describe(&self) -> String {
        format!(
            "floor {:.3} mm (tracker field {:.3}, noise {:.3} over {} sample{})",
            self.total_mm,
            self.field_mm,
            self.noise_mm,
            self.samples,
            if self.samples == 1 { "" } else { "s" }
        )
    }
}

impl TrackerSpec {
    /// What the tracker reports for a marker truly at (`p`, `r`) (tracker frame, mm): `None`
    /// when the marker faces away beyond the occlusion angle.
    pub fn observe(
        &self,
        p: &Vector3<f64>,
        r: &UnitQuaternion<f64>,
        rng: &mut impl Rng,
    ) -> Option<(Vector3<f64>, UnitQuaternion<f64>)> {
        let c = facing_cos(p, r, &self.marker_normal);
        if !(c >= self.occlusion_angle_deg.to_radians().cos()) {
            return None;
        }
        let (fp, fr) = self.field.apply(p, &r.to_rotation_matrix());
        let fr = UnitQuaternion::from_rotation_matrix(&fr);
        Some((self.noise.position(&fp, c, rng), self.noise.orientation(&fr, c, rng)))
    }

    /// The floor of a position averaged over `samples` at `distance_mm` from the tracker, the
    /// marker facing it, for a point `lever_mm` from the marker (the tool): the field's 3-D RMS
    /// (position, and orientation over the lever) and the averaged noise's.
    pub fn floor(&self, distance_mm: f64, samples: usize, lever_mm: f64) -> Floor {
        let f = self.field.spec();
        let field_mm = f.rms_mm.hypot(f.rms_deg.to_radians() * lever_mm);
        let n = samples.max(1) as f64;
        let noise_mm = (3.0f64.sqrt() * self.noise.position_sigma_mm(distance_mm))
            .hypot(3.0f64.sqrt() * self.noise.orientation_sigma_deg.to_radians() * lever_mm)
            / n.sqrt();
        Floor { field_mm, noise_mm, total_mm: field_mm.hypot(noise_mm), samples: samples.max(1) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::field::FieldSpec;

    fn spec(field: FieldSpec) -> TrackerSpec {
        TrackerSpec {
            rate_hz: 40.0,
            latency_ms: 3.0,
            latency_jitter_ms: 0.0,
            dropout: 0.0,
            frame_drop: 0.0,
            occlusion_angle_deg: 80.0,
            marker_normal: Vector3::z(),
            noise: TrackerNoise::by_distance(vec![(f64::INFINITY, 0.05)], 0.01),
            field: TrackerField::new(field),
            clock: TrackerClock::EXACT,
            stated_accuracy_mm: None,
        }
    }

    /// A marker facing away is occluded; averaging many observations leaves the field's error
    /// (not zero), and the floor says so.
    #[test]
    fn observations_carry_the_field_and_the_floor_names_it() {
        let t = spec(FieldSpec { rms_mm: 0.03, rms_deg: 0.01, ..FieldSpec::NONE });
        let p = Vector3::new(100.0, 3000.0, 200.0);
        // The visible axis (z) towards the tracker (−p direction): facing.
        let facing = UnitQuaternion::rotation_between(&Vector3::z(), &(-p)).unwrap();
        let away = UnitQuaternion::rotation_between(&Vector3::z(), &p).unwrap();
        let mut rng = crate::rng(3);
        assert!(t.observe(&p, &away, &mut rng).is_none());
        let n = 4000;
        let mean: Vector3<f64> =
            (0..n).map(|_| t.observe(&p, &facing, &mut rng).unwrap().0).sum::<Vector3<f64>>() / n as f64;
        let field = t.field.position_error(&p);
        assert!((mean - p - field).norm() < 0.004, "mean error {} vs field {}", (mean - p).norm(), field.norm());
        let f = t.floor(3000.0, 100, 0.0);
        assert!((f.field_mm - 0.03).abs() < 1e-12 && (f.noise_mm - 0.005).abs() < 1e-12, "{f:?}");
        assert!(f.describe().starts_with("floor 0.030 mm (tracker field 0.030, noise 0.005 over 100 samples)"));
    }
}

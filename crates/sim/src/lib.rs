//! The virtual cell: a true robot (a description plus injected geometric errors and Hayati
//! tilts), a tracker with a per-axis noise model, configuration sampling within joint limits,
//! and the injected errors of the paper's simulation study.
//!
//! Noise is applied to the measured position and to the measured orientation separately
//! (method.md): position noise is added to the marker origin, orientation noise is a small
//! rotation about the marker origin (about axes parallel to the tracker's). Units: mm and rad
//! inside, mm and degrees in [`NoiseModel`]'s fields as named.

#![cfg_attr(test, allow(clippy::expect_used, clippy::unwrap_used))]

pub mod clock;
pub mod field;
pub mod robot;
pub mod tracker;
pub mod truth;

pub use field::{FieldSpec, TrackerField};
pub use tracker::{Floor, TrackerSpec};
pub use truth::{TruthError, VirtualCellSpec};

use nalgebra::{Rotation3, SVector, UnitQuaternion, Vector3};
use rand::RngExt;
use rand::prelude::*;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};
use truepose_model::params::{ParamId, ParamKind, ParamSite, param_count};
use truepose_model::pose::Pose;
use truepose_model::{ErrorParams, Kinematics, KinematicsError, Measurement, NominalFrames, RobotDescription};

/// Shape of the per-axis tracker noise.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NoiseKind {
    /// No noise.
    None,
    /// Uniform in `[-h, h]` per axis (`h` = the given figure).
    Uniform,
    /// Gaussian with standard deviation equal to the given figure, per axis.
    Gaussian,
}

/// Tracker noise per axis, on position and orientation separately.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct NoiseModel {
    /// Distribution.
    pub kind: NoiseKind,
    /// Half-width (uniform) or σ (Gaussian) per position axis (mm).
    pub position_mm: f64,
    /// Half-width (uniform) or σ (Gaussian) per rotation axis (deg).
    pub orientation_deg: f64,
}

impl NoiseModel {
    /// The paper's noise: uniform in ±0.1 mm and ±0.1° per axis.
    pub const PAPER: NoiseModel = NoiseModel { kind: NoiseKind::Uniform, position_mm: 0.1, orientation_deg: 0.1 };

    /// No noise.
    pub const NONE: NoiseModel = NoiseModel { kind: NoiseKind::None, position_mm: 0.0, orientation_deg: 0.0 };

    /// Parses `none`, `uniform:POS_MM,ROT_DEG` or `gaussian:POS_MM,ROT_DEG`.
    pub fn parse(spec: &str) -> Result<Self, String> {
        if spec == "none" {
            return Ok(Self::NONE);
        }
        let err = || format!("noise `{spec}`: expected none, uniform:POS_MM,ROT_DEG or gaussian:POS_MM,ROT_DEG");
        let (kind, rest) = spec.split_once(':').ok_or_else(err)?;
        let kind = match kind {
            "uniform" => NoiseKind::Uniform,
            "gaussian" => NoiseKind::Gaussian,
            _ => return Err(err()),
        };
        let (p, r) = rest.split_once(',').ok_or_else(err)?;
        let p: f64 = p.trim().parse().map_err(|_| err())?;
        let r: f64 = r.trim().parse().map_err(|_| err())?;
        if !(p.is_finite() && r.is_finite() && p >= 0.0 && r >= 0.0) {
            return Err(format!("noise `{spec}`: figures must be finite and non-negative"));
        }
        Ok(Self { kind, position_mm: p, orientation_deg: r })
    }

    /// 1σ per position axis (mm).
    pub fn position_sigma_mm(&self) -> f64 {
        self.sigma(self.position_mm)
    }

    /// 1σ per rotation axis (deg).
    pub fn orientation_sigma_deg(&self) -> f64 {
        self.sigma(self.orientation_deg)
    }

    fn sigma(&self, v: f64) -> f64 {
        match self.kind {
            NoiseKind::None => 0.0,
            NoiseKind::Uniform => v / 3f64.sqrt(),
            NoiseKind::Gaussian => v,
        }
    }

    fn draw(&self, v: f64, rng: &mut impl Rng) -> f64 {
        match self.kind {
            NoiseKind::None => 0.0,
            NoiseKind::Uniform => rng.random_range(-v..=v),
            NoiseKind::Gaussian => {
                let z: f64 = StandardNormal.sample(rng);
                v * z
            }
        }
    }

    fn vector(&self, v: f64, rng: &mut impl Rng) -> Vector3<f64> {
        Vector3::new(self.draw(v, rng), self.draw(v, rng), self.draw(v, rng))
    }

    /// A noisy observation of `truth`: position and orientation perturbed separately.
    pub fn perturb(&self, truth: &Pose, rng: &mut impl Rng) -> Pose {
        let dp = self.vector(self.position_mm, rng);
        let dr = self.vector(self.orientation_deg.to_radians(), rng);
        let mut out = *truth;
        out.translation.vector += dp;
        out.rotation = Rotation3::new(dr) * truth.rotation;
        out
    }

    /// A noisy observation of a point.
    pub fn perturb_point(&self, truth: &Vector3<f64>, rng: &mut impl Rng) -> Vector3<f64> {
        truth + self.vector(self.position_mm, rng)
    }
}

/// Per-sample noise of an online tracker: Gaussian position noise whose 1σ per axis depends on
/// the distance from the tracker (each band's 3-D accuracy split evenly over the three axes,
/// σ = accuracy/√3; method.md) and grows with the marker's angle θ to the line of sight
/// (σ·(1 + `angle_gain`·(1 − cos θ))), optionally larger along the line of sight than across it
/// (`line_of_sight_ratio`, the 3-D σ kept), and Gaussian orientation noise, a small rotation
/// about the marker origin, growing with the angle the same way.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrackerNoise {
    /// (distance below which the band applies (mm), 3-D accuracy there (mm)), in increasing
    /// distance; the last band reaches every distance.
    pub accuracy_by_distance: Vec<(f64, f64)>,
    /// Orientation noise, 1σ per axis (deg).
    pub orientation_sigma_deg: f64,
    /// Growth of the noise with the marker's angle to the line of sight (0: none).
    pub angle_gain: f64,
    /// Position noise along the line of sight over that across it (1: isotropic).
    pub line_of_sight_ratio: f64,
}

impl TrackerNoise {
    /// Isotropic noise by distance, growing with nothing else.
    pub fn by_distance(accuracy_by_distance: Vec<(f64, f64)>, orientation_sigma_deg: f64) -> Self {
        Self { accuracy_by_distance, orientation_sigma_deg, angle_gain: 0.0, line_of_sight_ratio: 1.0 }
    }

    /// 1σ per position axis at `distance_mm` from the tracker, marker facing it (mm).
    pub fn position_sigma_mm(&self, distance_mm: f64) -> f64 {
        let band = self.accuracy_by_distance.iter().find(|(below, _)| distance_mm < *below);
        band.or(self.accuracy_by_distance.last()).map_or(0.0, |(_, a)| a / 3f64.sqrt())
    }

    /// The noise's growth at a marker whose axis makes `cos_angle` with the line to the tracker.
    pub fn angle_factor(&self, cos_angle: f64) -> f64 {
        1.0 + self.angle_gain * (1.0 - cos_angle.clamp(-1.0, 1.0))
    }

    /// A noisy observation of the marker position `p` (mm, tracker frame), its axis at
    /// `cos_angle` to the line of sight.
    pub fn position(&self, p: &Vector3<f64>, cos_angle: f64, rng: &mut impl Rng) -> Vector3<f64> {
        let s = self.position_sigma_mm(p.norm()) * self.angle_factor(cos_angle);
        let n = Vector3::new(gaussian(s, rng), gaussian(s, rng), gaussian(s, rng));
        let r = self.line_of_sight_ratio;
        if r == 1.0 || !(p.norm() > 0.0) {
            return p + n;
        }
        let los = p.normalize();
        let along = los * n.dot(&los);
        p + (along * r + (n - along)) * (3.0 / (r * r + 2.0)).sqrt()
    }

    /// A noisy observation of the marker orientation `r`, its axis at `cos_angle` to the line
    /// of sight.
    pub fn orientation(&self, r: &UnitQuaternion<f64>, cos_angle: f64, rng: &mut impl Rng) -> UnitQuaternion<f64> {
        let s = self.orientation_sigma_deg.to_radians() * self.angle_factor(cos_angle);
        UnitQuaternion::from_scaled_axis(Vector3::new(gaussian(s, rng), gaussian(s, rng), gaussian(s, rng))) * r
    }
}

/// Cosine of the angle between the marker's visible direction (`normal`, a unit vector in the
/// marker frame) and the line from the marker to the tracker.
pub fn facing_cos(p: &Vector3<f64>, r: &UnitQuaternion<f64>, normal: &Vector3<f64>) -> f64 {
    let z = r * normal;
    let n = p.norm();
    if n > 0.0 { -z.dot(p) / n } else { 1.0 }
}

fn gaussian(sigma: f64, rng: &mut impl Rng) -> f64 {
    let z: f64 = StandardNormal.sample(rng);
    z * sigma
}

/// The injected errors of the paper's study: base 0.5 mm / 0.5° on all six, every joint
/// Δα = Δa = Δd = Δθ = 0.3 (mm or °), marker 0.5 mm / 0.5° on all six. Hayati tilts zero.
pub fn paper_errors(dof: usize) -> ErrorParams {
    let mut e = ErrorParams::zeros(dof);
    for i in 0..param_count(dof) {
        let Some(id) = ParamId::from_index(dof, i) else { continue };
        let v = match (id.site, id.kind) {
            (ParamSite::Joint(_), ParamKind::Beta) => 0.0,
            (ParamSite::Joint(_), _) => 0.3,
            _ => 0.5,
        };
        e.as_mut_slice()[i] = id.unit().from_surface(v);
    }
    e
}

/// Adds Hayati tilts (deg) on the given 1-based joint rows.
pub fn with_tilts(mut e: ErrorParams, tilts_deg: &[(u8, f64)]) -> ErrorParams {
    for &(j, b) in tilts_deg {
        e.set(ParamId::joint(j, ParamKind::Beta), b.to_radians());
    }
    e
}

/// The virtual cell: the true robot and its tracker.
#[derive(Debug, Clone)]
pub struct VirtualCell<const N: usize> {
    /// The true kinematics (nominal description plus injected errors).
    pub truth: Kinematics<N>,
    /// The tracker's noise.
    pub noise: NoiseModel,
    /// The tracker's systematic error (none unless [`VirtualCell::with_field`]).
    pub field: TrackerField,
}

impl<const N: usize> VirtualCell<N> {
    /// Builds the true robot from a description, the cell's nominal frames and injected errors.
    pub fn new(
        robot: &RobotDescription,
        frames: &NominalFrames,
        errors: &ErrorParams,
        noise: NoiseModel,
    ) -> Result<Self, KinematicsError> {
        Ok(Self { truth: Kinematics::new(robot, frames, errors)?, noise, field: TrackerField::new(FieldSpec::NONE) })
    }

    /// The same cell measured by a tracker with this systematic error.
    pub fn with_field(self, field: TrackerField) -> Self {
        Self { field, ..self }
    }

    /// What the tracker reports before noise: the true marker pose through the field.
    fn seen(&self, q: &SVector<f64, N>) -> Pose {
        let t = self.truth.tracker_from_marker(q);
        let (p, r) = self.field.apply(&t.translation.vector, &t.rotation);
        Pose::from_parts(p.into(), r)
    }

    /// A full-pose tracker measurement at `q`.
    pub fn measure(&self, q: &SVector<f64, N>, rng: &mut impl Rng) -> Measurement<N> {
        Measurement::pose(*q, &self.noise.perturb(&self.seen(q), rng))
    }

    /// A position-only (point marker) measurement at `q`.
    pub fn measure_position(&self, q: &SVector<f64, N>, rng: &mut impl Rng) -> Measurement<N> {
        let p = self.seen(q).translation.vector;
        Measurement::position(*q, self.noise.perturb_point(&p, rng))
    }
}

/// `n` configurations drawn uniformly within the joint limits, clipped to ±180° per joint
/// (beyond that a revolute joint repeats itself).
pub fn random_configurations<const N: usize>(
    limits: &[(f64, f64); N],
    n: usize,
    rng: &mut impl Rng,
) -> Vec<SVector<f64, N>> {
    let pi = std::f64::consts::PI;
    (0..n)
        .map(|_| {
            SVector::<f64, N>::from_fn(|i, _| {
                let (lo, hi) = limits[i];
                rng.random_range(lo.max(-pi)..=hi.min(pi))
            })
        })
        .collect()
}

/// A seeded RNG, so every scenario is reproducible from its seed.
pub fn rng(seed: u64) -> StdRng {
    StdRng::seed_from_u64(seed)
}

#[cfg(test)]
mod tests {
    use super::*;
    use truepose_model::builtin;

    #[test]
    fn noise_spec_parses_and_rejects() {
        assert_eq!(NoiseModel::parse("uniform:0.1,0.1"), Ok(NoiseModel::PAPER));
        assert_eq!(NoiseModel::parse("none"), Ok(NoiseModel::NONE));
        assert!(NoiseModel::parse("gaussian:0.05,0.01").is_ok());
        assert!(NoiseModel::parse("uniform:0.1").is_err());
        assert!(NoiseModel::parse("cauchy:1,1").is_err());
        assert!(NoiseModel::parse("uniform:-1,1").is_err());
    }

    #[test]
    fn uniform_noise_is_bounded_and_has_the_stated_sigma() {
        let mut r = rng(5);
        let truth = Pose::identity();
        let n = 20_000;
        let (mut max_p, mut sum2) = (0.0f64, 0.0);
        for _ in 0..n {
            let m = NoiseModel::PAPER.perturb(&truth, &mut r);
            let p = m.translation.vector;
            max_p = max_p.max(p.amax());
            sum2 += p.x * p.x;
            // Orientation noise does not move the position (noise about the marker origin).
            let w = truepose_model::pose::so3_log(&m.rotation);
            assert!(w.amax() <= 0.1f64.to_radians() * 1.0001);
        }
        assert!(max_p <= 0.1);
        let sigma = (sum2 / n as f64).sqrt();
        assert!((sigma / NoiseModel::PAPER.position_sigma_mm() - 1.0).abs() < 0.03, "sigma {sigma}");
    }

    #[test]
    fn paper_errors_are_the_papers() {
        let e = paper_errors(6);
        assert!((e.get(ParamId::base(ParamKind::X)) - 0.5).abs() < 1e-15);
        assert!((e.get(ParamId::base(ParamKind::Gamma)) - 0.5f64.to_radians()).abs() < 1e-15);
        assert!((e.get(ParamId::joint(3, ParamKind::D)) - 0.3).abs() < 1e-15);
        assert_eq!(e.get(ParamId::joint(3, ParamKind::Beta)), 0.0);
        let cell =
            VirtualCell::<6>::new(&builtin::ur10(), &NominalFrames::paper(), &e, NoiseModel::NONE).expect("cell");
        let qs = random_configurations(cell.truth.limits(), 10, &mut rng(1));
        assert!(qs.iter().all(|q| cell.truth.within_limits(q)));
    }
}

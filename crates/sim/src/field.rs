//! The tracker's systematic volumetric error: a smooth field over the tracker's volume that no
//! averaging removes, as a real tracker's geometric misalignments (offsets, tilts, eccentricities
//! of its axes and a range scale: NIST09, NETW in reference/realism.md) leave it.
//!
//! The field is a sum of [`WAVES`] plane waves with random directions, wavelengths between
//! `wavelength_mm` and twice that, and random phases, fixed by `seed`: smooth at the scale of a
//! robot's reach, the same at the same place, different across the volume. Its position part is
//! scaled so its 3-D RMS over the volume is `rms_mm`, its orientation part (a small rotation
//! about the marker origin) so its 3-D RMS is `rms_deg`. With `line_of_sight_ratio` r ≠ 1 the
//! component along the line of sight is r times the others (a camera pair's depth error: ±0.74
//! mm along it against ±0.12 mm across, Krumpek et al. 2025), the 3-D RMS kept. Units: mm, rad.

use nalgebra::{Rotation3, Vector3};
use rand::RngExt;
use rand::prelude::*;

/// Plane waves in the field.
pub const WAVES: usize = 8;

/// The field's parameters (surface units, as in the virtual-cell file).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FieldSpec {
    /// 3-D RMS of the position error over the volume (mm).
    pub rms_mm: f64,
    /// 3-D RMS of the orientation error (deg).
    pub rms_deg: f64,
    /// Shortest wavelength (mm).
    pub wavelength_mm: f64,
    /// Along-line-of-sight to across ratio.
    pub line_of_sight_ratio: f64,
    /// Seed of the directions and phases.
    pub seed: u64,
}

impl FieldSpec {
    /// No field.
    pub const NONE: FieldSpec =
        FieldSpec { rms_mm: 0.0, rms_deg: 0.0, wavelength_mm: 2000.0, line_of_sight_ratio: 1.0, seed: 0 };
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Wave {
    k: Vector3<f64>,
    phase: f64,
    position: Vector3<f64>,
    rotation: Vector3<f64>,
}

/// A realised field.
#[derive(Debug, Clone, PartialEq)]
pub struct TrackerField {
    spec: FieldSpec,
    waves: [Wave; WAVES],
    /// The anisotropy's normalisation: the 3-D RMS stays `rms_mm`.
    los_scale: f64,
}

fn unit(rng: &mut StdRng) -> Vector3<f64> {
    loop {
        let v = Vector3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
        let n = v.norm();
        if n > 0.1 && n <= 1.0 {
            return v / n;
        }
    }
}

impl TrackerField {
    /// The field of `spec`.
    pub fn new(spec: FieldSpec) -> Self {
        let mut rng = StdRng::seed_from_u64(spec.seed ^ 0x0074_7261_636b_6572);
        // E|Σ a_k sin(·)|² = WAVES/2 for unit amplitudes a_k and independent phases.
        let amp = (2.0 / WAVES as f64).sqrt();
        let waves = std::array::from_fn(|_| {
            let lambda = spec.wavelength_mm * rng.random_range(1.0..2.0);
            Wave {
                k: unit(&mut rng) * (std::f64::consts::TAU / lambda),
                phase: rng.random_range(0.0..std::f64::consts::TAU),
                position: unit(&mut rng) * (amp * spec.rms_mm),
                rotation: unit(&mut rng) * (amp * spec.rms_deg.to_radians()),
            }
        });
        let r = spec.line_of_sight_ratio;
        Self { spec, waves, los_scale: (3.0 / (r * r + 2.0)).sqrt() }
    }

    /// The parameters.
    pub fn spec(&self) -> &FieldSpec {
        &self.spec
    }

    /// Whether the field is zero everywhere.
    pub fn is_zero(&self) -> bool {
        !(self.spec.rms_mm > 0.0 || self.spec.rms_deg > 0.0)
    }

    /// The position error at `p` (tracker frame, mm): what the tracker adds to a marker there.
    pub fn position_error(&self, p: &Vector3<f64>) -> Vector3<f64> {
        let f: Vector3<f64> = self.waves.iter().map(|w| w.position * (w.k.dot(p) + w.phase).sin()).sum();
        let r = self.spec.line_of_sight_ratio;
        if r == 1.0 || !(p.norm() > 0.0) {
            return f;
        }
        let los = p.normalize();
        let along = los * f.dot(&los);
        (along * r + (f - along)) * self.los_scale
    }

    /// The orientation error at `p`: a rotation vector (rad), applied about the marker origin.
    pub fn rotation_error(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.waves.iter().map(|w| w.rotation * (w.k.dot(p) + w.phase + 1.0).sin()).sum()
    }

    /// What the tracker reports for a marker truly at (`p`, `r`), before noise.
    pub fn apply(&self, p: &Vector3<f64>, r: &Rotation3<f64>) -> (Vector3<f64>, Rotation3<f64>) {
        if self.is_zero() {
            return (*p, *r);
        }
        (p + self.position_error(p), Rotation3::new(self.rotation_error(p)) * r)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn volume(n: usize) -> Vec<Vector3<f64>> {
        let mut rng = StdRng::seed_from_u64(9);
        (0..n)
            .map(|_| {
                Vector3::new(
                    rng.random_range(-1500.0..1500.0),
                    rng.random_range(2000.0..5000.0),
                    rng.random_range(-1000.0..1000.0),
                )
            })
            .collect()
    }

    /// Over the volume the field has the stated 3-D RMS (position and orientation), is smooth
    /// (a millimetre away it has barely changed) and is fixed by its seed.
    #[test]
    fn the_field_has_its_stated_rms_and_is_smooth() {
        let spec = FieldSpec { rms_mm: 0.03, rms_deg: 0.01, ..FieldSpec::NONE };
        // The RMS is the ensemble's: average it over seeds.
        let (mut p2, mut r2, mut n) = (0.0, 0.0, 0.0);
        for seed in 0..40 {
            let f = TrackerField::new(FieldSpec { seed, ..spec });
            for p in volume(200) {
                p2 += f.position_error(&p).norm_squared();
                r2 += f.rotation_error(&p).norm_squared();
                n += 1.0;
            }
        }
        let (rms_p, rms_r) = ((p2 / n).sqrt(), (r2 / n).sqrt().to_degrees());
        assert!((rms_p / 0.03 - 1.0).abs() < 0.08, "position RMS {rms_p}");
        assert!((rms_r / 0.01 - 1.0).abs() < 0.08, "orientation RMS {rms_r}");
        let f = TrackerField::new(spec);
        for p in volume(50) {
            let d = (f.position_error(&p) - f.position_error(&(p + Vector3::new(1.0, 1.0, 1.0)))).norm();
            assert!(d < 0.03 * 0.01, "changes by {d} mm over 1.7 mm");
        }
        assert_eq!(TrackerField::new(spec), f);
        assert_ne!(TrackerField::new(FieldSpec { seed: 1, ..spec }), f);
        let zero = TrackerField::new(FieldSpec::NONE);
        assert!(zero.is_zero());
        assert_eq!(zero.position_error(&Vector3::new(1.0, 3000.0, 0.0)), Vector3::zeros());
    }

    /// With a line-of-sight ratio the component along the line of sight is that many times the
    /// ones across, the 3-D RMS kept.
    #[test]
    fn line_of_sight_anisotropy() {
        let spec = FieldSpec { rms_mm: 0.3, line_of_sight_ratio: 6.0, ..FieldSpec::NONE };
        let (mut along, mut across, mut total, mut n) = (0.0, 0.0, 0.0, 0.0);
        for seed in 0..400 {
            let f = TrackerField::new(FieldSpec { seed, ..spec });
            for p in volume(50) {
                let e = f.position_error(&p);
                let a = e.dot(&p.normalize());
                along += a * a;
                across += (e.norm_squared() - a * a) / 2.0;
                total += e.norm_squared();
                n += 1.0;
            }
        }
        let ratio = (along / across).sqrt();
        assert!((ratio / 6.0 - 1.0).abs() < 0.1, "ratio {ratio}");
        assert!(((total / n).sqrt() / 0.3 - 1.0).abs() < 0.1);
    }
}

//! The error parameters and their stable names.
//!
//! For a robot with `N` joints the full parameter vector has `12 + 5N` entries, in this order:
//! - `base.{x,y,z,alpha,beta,gamma}`: the base error `ΔT_MB = rotx(α)·roty(β)·rotz(γ)·trans(x,y,z)`,
//!   with `tracker_from_base = tracker_from_base_nominal · ΔT_MB`;
//! - `j<i>.{alpha,a,d,theta,beta}` for each joint row i (1-based): additive errors of the row's
//!   α, a, d, θ and Hayati tilt β (in modified DH, row i's α and a are α_{i-1}, a_{i-1});
//! - `marker.{x,y,z,alpha,beta,gamma}`: `flange_from_marker = flange_from_marker_nominal · ΔT_ER`.
//!
//! A robot file decides which of them its model estimates ([`active_params`]): the paper's 36
//! (base 6, α a d θ per joint, marker 6), plus β and minus d on rows marked `parallel`.
//! Values inside are mm and rad; files and reports use mm and degrees ([`ParamUnit`]).

use crate::robot::RobotDescription;
use std::fmt;

/// Where a parameter acts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum ParamSite {
    /// The base frame error `ΔT_MB`.
    Base,
    /// Joint row, 0-based index (named 1-based: `j1` is index 0).
    Joint(u8),
    /// The marker frame error `ΔT_ER`.
    Marker,
}

/// Which quantity of its site a parameter is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum ParamKind {
    /// Translation along x (frames).
    X,
    /// Translation along y (frames).
    Y,
    /// Translation along z (frames).
    Z,
    /// Rotation about x (frames) or link twist α (joints).
    Alpha,
    /// Rotation about y (frames) or Hayati tilt β (joints).
    Beta,
    /// Rotation about z (frames).
    Gamma,
    /// Link length a (joints).
    A,
    /// Link offset d (joints).
    D,
    /// Joint-angle offset θ (joints).
    Theta,
}

/// The unit class of a parameter.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ParamUnit {
    /// mm inside and outside.
    Length,
    /// rad inside, degrees outside.
    Angle,
}

impl ParamUnit {
    /// The unit's name at the user's surface.
    pub fn surface_name(self) -> &'static str {
        match self {
            ParamUnit::Length => "mm",
            ParamUnit::Angle => "deg",
        }
    }

    /// Internal value (mm or rad) to surface value (mm or deg).
    pub fn to_surface(self, v: f64) -> f64 {
        match self {
            ParamUnit::Length => v,
            ParamUnit::Angle => v.to_degrees(),
        }
    }

    /// Surface value (mm or deg) to internal value (mm or rad).
    pub fn from_surface(self, v: f64) -> f64 {
        match self {
            ParamUnit::Length => v,
            ParamUnit::Angle => v.to_radians(),
        }
    }
}

/// One error parameter.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct ParamId {
    /// Where it acts.
    pub site: ParamSite,
    /// What it is.
    pub kind: ParamKind,
}

const FRAME_KINDS: [ParamKind; 6] =
    [ParamKind::X, ParamKind::Y, ParamKind::Z, ParamKind::Alpha, ParamKind::Beta, ParamKind::Gamma];
const JOINT_KINDS: [ParamKind; 5] = [ParamKind::Alpha, ParamKind::A, ParamKind::D, ParamKind::Theta, ParamKind::Beta];

/// Length of the full parameter vector for `n` joints.
pub const fn param_count(n: usize) -> usize {
    12 + 5 * n
}

impl ParamId {
    /// A base-frame parameter.
    pub const fn base(kind: ParamKind) -> Self {
        Self { site: ParamSite::Base, kind }
    }

    /// A joint parameter, `joint` 1-based as in its name.
    pub const fn joint(joint: u8, kind: ParamKind) -> Self {
        Self { site: ParamSite::Joint(joint - 1), kind }
    }

    /// A marker-frame parameter.
    pub const fn marker(kind: ParamKind) -> Self {
        Self { site: ParamSite::Marker, kind }
    }

    /// The parameter at `index` of the full vector for `n` joints.
    pub fn from_index(n: usize, index: usize) -> Option<Self> {
        if index < 6 {
            Some(Self { site: ParamSite::Base, kind: FRAME_KINDS[index] })
        } else if index < 6 + 5 * n {
            let k = index - 6;
            Some(Self { site: ParamSite::Joint((k / 5) as u8), kind: JOINT_KINDS[k % 5] })
        } else if index < param_count(n) {
            Some(Self { site: ParamSite::Marker, kind: FRAME_KINDS[index - 6 - 5 * n] })
        } else {
            None
        }
    }

    /// Index in the full vector for `n` joints; `None` if the kind does not belong to the site
    /// or the joint does not exist.
    pub fn index(&self, n: usize) -> Option<usize> {
        match self.site {
            ParamSite::Base => FRAME_KINDS.iter().position(|k| *k == self.kind),
            ParamSite::Joint(j) if (j as usize) < n => {
                JOINT_KINDS.iter().position(|k| *k == self.kind).map(|k| 6 + 5 * j as usize + k)
            }
            ParamSite::Joint(_) => None,
            ParamSite::Marker => FRAME_KINDS.iter().position(|k| *k == self.kind).map(|k| 6 + 5 * n + k),
        }
    }

    /// mm or rad.
    pub fn unit(&self) -> ParamUnit {
        match self.kind {
            ParamKind::X | ParamKind::Y | ParamKind::Z | ParamKind::A | ParamKind::D => ParamUnit::Length,
            _ => ParamUnit::Angle,
        }
    }

    /// Parses a stable name such as `base.x`, `j3.d`, `j4.beta`, `marker.gamma` for a robot
    /// with `n` joints.
    pub fn parse(name: &str, n: usize) -> Option<Self> {
        let (site, kind) = name.split_once('.')?;
        let site = match site {
            "base" => ParamSite::Base,
            "marker" => ParamSite::Marker,
            s => {
                let j: u8 = s.strip_prefix('j')?.parse().ok()?;
                if j == 0 {
                    return None;
                }
                ParamSite::Joint(j - 1)
            }
        };
        let kind = match kind {
            "x" => ParamKind::X,
            "y" => ParamKind::Y,
            "z" => ParamKind::Z,
            "alpha" => ParamKind::Alpha,
            "beta" => ParamKind::Beta,
            "gamma" => ParamKind::Gamma,
            "a" => ParamKind::A,
            "d" => ParamKind::D,
            "theta" => ParamKind::Theta,
            _ => return None,
        };
        let id = Self { site, kind };
        id.index(n).map(|_| id)
    }
}

impl serde::Serialize for ParamId {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

impl<'de> serde::Deserialize<'de> for ParamId {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let name = String::deserialize(d)?;
        // The joint count is checked where the parameter meets a robot.
        ParamId::parse(&name, u8::MAX as usize).ok_or_else(|| {
            serde::de::Error::custom(format!("`{name}` is not a parameter name (base.x, j3.d, marker.gamma, ...)"))
        })
    }
}

impl fmt::Display for ParamId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let kind = match self.kind {
            ParamKind::X => "x",
            ParamKind::Y => "y",
            ParamKind::Z => "z",
            ParamKind::Alpha => "alpha",
            ParamKind::Beta => "beta",
            ParamKind::Gamma => "gamma",
            ParamKind::A => "a",
            ParamKind::D => "d",
            ParamKind::Theta => "theta",
        };
        match self.site {
            ParamSite::Base => write!(f, "base.{kind}"),
            ParamSite::Joint(j) => write!(f, "j{}.{kind}", j + 1),
            ParamSite::Marker => write!(f, "marker.{kind}"),
        }
    }
}

/// The parameters a robot description estimates, in full-vector order: base 6, per joint
/// α a d θ (β instead of d on `parallel` rows), marker 6.
pub fn active_params(robot: &RobotDescription) -> Vec<ParamId> {
    let n = robot.dof();
    (0..param_count(n))
        .filter_map(|i| ParamId::from_index(n, i))
        .filter(|p| match p.site {
            ParamSite::Joint(j) => {
                let parallel = robot.joints[j as usize].parallel;
                match p.kind {
                    ParamKind::Beta => parallel,
                    ParamKind::D => !parallel,
                    _ => true,
                }
            }
            _ => true,
        })
        .collect()
}

/// A full error-parameter vector (mm, rad) for a robot with `dof` joints.
#[derive(Debug, Clone, PartialEq)]
pub struct ErrorParams {
    dof: usize,
    values: Vec<f64>,
}

impl ErrorParams {
    /// All errors zero: the nominal model.
    pub fn zeros(dof: usize) -> Self {
        Self { dof, values: vec![0.0; param_count(dof)] }
    }

    /// From a full vector (mm, rad); `None` if the length is not `12 + 5·dof`.
    pub fn from_vec(dof: usize, values: Vec<f64>) -> Option<Self> {
        (values.len() == param_count(dof)).then_some(Self { dof, values })
    }

    /// Number of joints.
    pub fn dof(&self) -> usize {
        self.dof
    }

    /// The full vector (mm, rad).
    pub fn as_slice(&self) -> &[f64] {
        &self.values
    }

    /// The full vector, mutable.
    pub fn as_mut_slice(&mut self) -> &mut [f64] {
        &mut self.values
    }

    /// The value of one parameter (mm or rad); 0 for a parameter outside this robot.
    pub fn get(&self, id: ParamId) -> f64 {
        id.index(self.dof).map_or(0.0, |i| self.values[i])
    }

    /// Sets one parameter (mm or rad); returns false if it does not belong to this robot.
    pub fn set(&mut self, id: ParamId, value: f64) -> bool {
        match id.index(self.dof) {
            Some(i) => {
                self.values[i] = value;
                true
            }
            None => false,
        }
    }

    /// `(id, value)` for every entry.
    pub fn iter(&self) -> impl Iterator<Item = (ParamId, f64)> + '_ {
        self.values.iter().enumerate().filter_map(|(i, v)| ParamId::from_index(self.dof, i).map(|p| (p, *v)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_through_index_and_parse() {
        let n = 6;
        for i in 0..param_count(n) {
            let id = ParamId::from_index(n, i).expect("index in range");
            assert_eq!(id.index(n), Some(i));
            assert_eq!(ParamId::parse(&id.to_string(), n), Some(id), "{id}");
        }
        assert_eq!(ParamId::from_index(n, param_count(n)), None);
        assert_eq!(ParamId::parse("j7.d", n), None);
        assert_eq!(ParamId::parse("j0.d", n), None);
        assert_eq!(ParamId::parse("base.a", n), None);
        assert_eq!(ParamId::parse("marker.gamma", n), Some(ParamId::marker(ParamKind::Gamma)));
        assert_eq!(ParamId::joint(3, ParamKind::D).to_string(), "j3.d");
        assert_eq!(ParamId::joint(4, ParamKind::Beta).to_string(), "j4.beta");
    }
}

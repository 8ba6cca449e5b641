//! What identification takes and gives: the problem, the options, the fit summary, the estimates
//! and the errors (the solver is [`crate::solve`]).

use crate::analysis::Identifiability;
use crate::metrics::PerAxis;
use serde::{Deserialize, Serialize};
use truepose_model::params::ParamId;
use truepose_model::{
    CellDescription, ErrorParams, Kinematics, KinematicsError, Measurement, NominalFrames, RobotDescription,
};

/// Where the nominal `tracker_from_base` came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BaseSource {
    /// The cell file.
    Cell,
    /// The first full-pose measurement: `T_M_B = T_M_R · (T_B_E(q) · T_E_R)⁻¹` (the paper's way).
    FirstMeasurement,
    /// A least-squares point fit (Kabsch) of all positions (position-only data).
    PointFit,
}

/// What to identify.
#[derive(Debug, Clone, Copy)]
pub struct Problem<'a, const N: usize> {
    /// The robot model (its parameter set: [`active_params`]).
    pub robot: &'a RobotDescription,
    /// Nominal frames and tracker noise.
    pub cell: &'a CellDescription,
    /// The measurements.
    pub data: &'a [Measurement<N>],
}

/// Solver options.
#[derive(Debug, Clone)]
pub struct Options {
    /// Huber loss (default on).
    pub robust: bool,
    /// Exclude detected outliers and refit (default on).
    pub exclude_outliers: bool,
    /// LM iteration limit per fit (default 100).
    pub max_iterations: usize,
    /// Candidate parameters; the robot's own set when `None`.
    pub parameters: Option<Vec<ParamId>>,
}

impl Default for Options {
    fn default() -> Self {
        Self { robust: true, exclude_outliers: true, max_iterations: 100, parameters: None }
    }
}

/// How the final fit ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Convergence {
    /// The step fell below tolerance.
    Step,
    /// The cost stopped decreasing.
    Cost,
}

/// A measurement flagged as an outlier.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Outlier {
    /// 0-based index into the dataset.
    pub index: usize,
    /// Whitened residual norm (in σ).
    pub norm_sigma: f64,
    /// Position error (mm).
    pub position_error_mm: f64,
    /// Orientation error (deg), for full-pose measurements.
    pub orientation_error_deg: Option<f64>,
}

/// Residual and convergence statistics.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FitSummary {
    /// LM iterations over all rounds.
    pub iterations: usize,
    /// Robust-scale and outlier rounds.
    pub rounds: usize,
    /// How the last fit stopped.
    pub convergence: Convergence,
    /// Cost at the nominal model (Σ ρ, in σ²).
    pub initial_cost: f64,
    /// Cost at the solution.
    pub final_cost: f64,
    /// Robust scale `c` of the Huber threshold (1 when the noise figures fit the data).
    pub robust_scale: f64,
    /// A posteriori variance factor `Σ r² / (equations − parameters)` over inliers (≈ 1 when
    /// the cell's noise figures are right).
    pub variance_factor: f64,
    /// Equations used (inliers).
    pub equations: usize,
    /// Measurements used (inliers).
    pub poses_used: usize,
    /// Outliers (excluded when the option is on).
    pub outliers: Vec<Outlier>,
    /// RMS position residual over inliers (mm).
    pub rms_position_mm: f64,
    /// RMS orientation residual over inliers (deg), full-pose data only.
    pub rms_orientation_deg: Option<f64>,
    /// Largest position residual over inliers (mm).
    pub max_position_mm: f64,
    /// Per-axis mean absolute error of the nominal model on the inliers.
    pub before: PerAxis,
    /// Per-axis mean absolute error of the calibrated model on the inliers.
    pub after: PerAxis,
    /// Every measurement's error before and after, in dataset order (the source paper's Fig. 9).
    #[serde(default)]
    pub per_pose: Vec<PoseResidual>,
}

/// One measurement's error against the nominal and the calibrated model.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PoseResidual {
    /// Position error of the nominal model (mm).
    pub before_mm: f64,
    /// Position error of the calibrated model (mm).
    pub after_mm: f64,
    /// Orientation error of the nominal model (deg), full-pose data only.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub before_deg: Option<f64>,
    /// Orientation error of the calibrated model (deg), full-pose data only.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub after_deg: Option<f64>,
    /// Excluded from the fit as an outlier.
    pub outlier: bool,
}

/// One estimated parameter.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Estimate {
    /// The parameter.
    pub id: ParamId,
    /// Estimated error (mm or rad).
    pub value: f64,
    /// 1σ (mm or rad), from the a priori noise.
    pub sigma: f64,
}

/// The result of an identification.
#[derive(Debug, Clone)]
pub struct Identification<const N: usize> {
    /// Nominal frames used (with the resolved nominal base).
    pub frames: NominalFrames,
    /// Where the nominal base came from.
    pub base_source: BaseSource,
    /// The full error vector: estimates, all other parameters 0.
    pub errors: ErrorParams,
    /// Estimated parameters with 1σ, in the order of `analysis.estimated`.
    pub estimates: Vec<Estimate>,
    /// Covariance of the estimates (row-major, internal units).
    pub covariance: Vec<f64>,
    /// Identifiability analysis.
    pub analysis: Identifiability,
    /// Fit statistics.
    pub fit: FitSummary,
}

impl<const N: usize> Identification<N> {
    /// The calibrated model.
    pub fn model(&self, robot: &RobotDescription) -> Result<Kinematics<N>, KinematicsError> {
        Kinematics::new(robot, &self.frames, &self.errors)
    }

    /// 1σ of a combination (or parameter) carried by `p`, if `p` was estimated.
    pub fn sigma_of(&self, p: ParamId) -> Option<f64> {
        self.estimates.iter().find(|e| e.id == p).map(|e| e.sigma)
    }
}

/// Why an identification failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum IdentifyError {
    /// No measurements.
    #[error("the dataset has no measurements")]
    NoData,
    /// A measurement holds a NaN or infinity.
    #[error("measurement {index} (0-based) holds a non-finite number")]
    NonFinite {
        /// 0-based index.
        index: usize,
    },
    /// Too few equations for the identifiable parameters.
    #[error(
        "{poses} poses give {equations} equations, but the model has {identifiable} identifiable parameters: \
         at least {needed} poses are needed (three times that is a sound calibration)"
    )]
    NotEnoughPoses {
        /// Measurements given.
        poses: usize,
        /// Equations they give.
        equations: usize,
        /// Identifiable parameters of the model for this measurement kind.
        identifiable: usize,
        /// Minimum number of poses.
        needed: usize,
    },
    /// The nominal base could not be estimated.
    #[error("cannot estimate the nominal tracker_from_base: {0}")]
    Base(String),
    /// LM did not converge within the iteration limit.
    #[error("Levenberg–Marquardt did not converge in {iterations} iterations (cost {cost:.6e})")]
    NotConverged {
        /// Iterations run.
        iterations: usize,
        /// Cost reached.
        cost: f64,
    },
    /// A linear-algebra step failed.
    #[error("linear algebra failed: {0}")]
    Numerical(String),
    /// The robot does not fit the model type.
    #[error(transparent)]
    Model(#[from] KinematicsError),
}

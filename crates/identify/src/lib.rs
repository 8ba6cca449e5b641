//! Offline identification of the kinematic error model from tracker measurements.
//!
//! 1. [`analysis`]: identifiability on the column-scaled, noise-whitened Jacobian at the nominal
//!    model — numerical rank, parameters that are invisible, groups separable only as sums (or
//!    other fixed combinations), and the minimal identifiable set that is actually estimated.
//! 2. [`solve`]: weighted Levenberg–Marquardt over stacked 6-DOF (or 3-DOF) residuals, position
//!    and orientation weighted by the tracker's 1σ figures, with a Huber loss and outlier
//!    exclusion; 1σ of every estimate from the covariance.
//! 3. [`metrics`]: per-axis mean absolute errors, the paper's evaluation index.
//! 4. [`plan`]: which poses to measure (observability indices O1/O3/O4, DETMAX exchange).
//! 5. [`uncertainty`]: the pose uncertainty the parameter covariance implies at a configuration.
//!
//! Offline only: this crate allocates freely and must never be a dependency of a real-time crate.
//! Dense linear algebra is faer's (`Par::Seq`: at these sizes threads only add wake-up latency).

#![cfg_attr(test, allow(clippy::expect_used, clippy::unwrap_used))]

pub mod analysis;
mod design;
pub mod metrics;
pub mod plan;
pub mod problem;
pub mod solve;
pub mod uncertainty;

pub use analysis::{Combination, Group, Identifiability};
pub use metrics::PerAxis;
pub use plan::{Criterion, DesignQuality, PlanError, Planner, PosePlan};
pub use solve::{
    BaseSource, Convergence, FitSummary, Identification, IdentifyError, Options, Outlier, PoseResidual, Problem,
    identify,
};
pub use uncertainty::{PoseUncertainty, Propagator, UncertaintyError};

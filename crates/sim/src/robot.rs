//! The virtual robot's non-geometric behaviour, which no geometric calibration removes:
//! gravity-dependent compliance of joints 2 and 3, slow thermal growth of the two long links,
//! repeatability noise, and a servo with a dead time, a first-order response and a velocity
//! limit.
//!
//! Joint readings (what the encoders report) are the servo's positions; the links additionally
//! deflect under gravity, so the true pose is the geometric truth evaluated at the deflected
//! joints, with thermally grown links. Units: rad, mm, s.

use nalgebra::SVector;
use rand::RngExt;
use rand::prelude::*;
use serde::{Deserialize, Serialize};
use truepose_model::params::{ParamId, ParamKind};
use truepose_model::{ErrorParams, Kinematics, KinematicsError, NominalFrames, Pose, RobotDescription};

/// Commands queued within the dead time at most (more apply the oldest at once).
const PENDING_MAX: usize = 8192;

/// A move this large (rad, largest joint) re-draws the whole repeatability offset.
pub const REPEATABILITY_MOVE_RAD: f64 = 0.01;

/// Non-geometric effects.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct NonGeometric {
    /// Deflection of joint 2 with the arm horizontal and stretched (rad).
    pub compliance_j2_rad: f64,
    /// Deflection of joint 3 with the forearm horizontal (rad).
    pub compliance_j3_rad: f64,
    /// Final temperature rise of the links (K).
    pub thermal_rise_k: f64,
    /// Thermal time constant (s).
    pub thermal_tau_s: f64,
    /// Linear expansion coefficient (1/K), aluminium.
    pub expansion_per_k: f64,
    /// Repeatability: uniform per-joint offset drawn for every new commanded target (± rad).
    pub repeatability_rad: f64,
    /// Servo time constant (s).
    pub servo_tau_s: f64,
    /// Servo dead time (s): a command starts moving the joints this long after it was sent.
    #[serde(default)]
    pub servo_delay_s: f64,
    /// Joint velocity limit (rad/s).
    pub max_velocity_rad_s: f64,
}

impl NonGeometric {
    /// The same servo without the effects a geometric model cannot hold: no compliance, no
    /// thermal growth, perfect repeatability.
    pub fn geometric_only(self) -> Self {
        Self { compliance_j2_rad: 0.0, compliance_j3_rad: 0.0, thermal_rise_k: 0.0, repeatability_rad: 0.0, ..self }
    }
}

/// The virtual robot: geometric truth plus [`NonGeometric`] effects, stepped in time.
#[derive(Debug)]
pub struct VirtualRobot {
    robot: RobotDescription,
    frames: NominalFrames,
    errors: ErrorParams,
    effects: NonGeometric,
    truth: Kinematics<6>,
    q: SVector<f64, 6>,
    qd: SVector<f64, 6>,
    command: SVector<f64, 6>,
    /// Commands not yet in effect: (sim time they take effect, joints), in order.
    pending: std::collections::VecDeque<(f64, SVector<f64, 6>)>,
    offset: SVector<f64, 6>,
    time_s: f64,
    rebuilt_at_s: f64,
    rng: StdRng,
}

impl VirtualRobot {
    /// A robot at rest at `q0`.
    pub fn new(
        robot: &RobotDescription,
        frames: &NominalFrames,
        errors: &ErrorParams,
        effects: NonGeometric,
        q0: SVector<f64, 6>,
        seed: u64,
    ) -> Result<Self, KinematicsError> {
        Ok(Self {
            robot: robot.clone(),
            frames: *frames,
            errors: errors.clone(),
            effects,
            truth: Kinematics::new(robot, frames, errors)?,
            q: q0,
            qd: SVector::zeros(),
            command: q0,
            pending: std::collections::VecDeque::new(),
            offset: SVector::zeros(),
            time_s: 0.0,
            rebuilt_at_s: 0.0,
            rng: StdRng::seed_from_u64(seed),
        })
    }

    /// Sets the joint command. Moving draws a new repeatability offset in proportion to the move:
    /// a move of [`REPEATABILITY_MOVE_RAD`] or more lands anywhere in the repeatability band, a
    /// small corrective move of a few µrad barely disturbs where the robot sits (friction and
    /// backlash are taken up by the approach, not by the touch-up).
    /// The command takes effect after the servo's dead time.
    pub fn command(&mut self, q: SVector<f64, 6>) {
        self.command_at(q, self.time_s + self.effects.servo_delay_s);
    }

    /// Sets the joint command sent at `sent_s` (simulated time): it takes effect the servo's dead
    /// time later (now, if that is already past), after every command before it.
    pub fn command_sent_at(&mut self, q: SVector<f64, 6>, sent_s: f64) {
        self.command_at(q, sent_s + self.effects.servo_delay_s);
    }

    fn command_at(&mut self, q: SVector<f64, 6>, at_s: f64) {
        let after = self.pending.back().map_or(self.time_s, |p| p.0);
        let at = if at_s >= after { at_s } else { after }; // NaN-safe: a NaN time is "now"
        if self.pending.len() >= PENDING_MAX
            && let Some((_, q)) = self.pending.pop_front()
        {
            self.apply(q);
        }
        self.pending.push_back((at, q));
    }

    fn apply(&mut self, q: SVector<f64, 6>) {
        let moved = (q - self.command).amax();
        let r = self.effects.repeatability_rad;
        if moved > 0.0 && r > 0.0 {
            let share = (moved / REPEATABILITY_MOVE_RAD).min(1.0);
            let fresh: SVector<f64, 6> = SVector::from_fn(|_, _| self.rng.random_range(-r..=r));
            self.offset = self.offset * (1.0 - share) + fresh * share;
        }
        self.command = q;
    }

    /// The newest joint command, in effect or not yet (rad).
    pub fn target(&self) -> SVector<f64, 6> {
        self.pending.back().map_or(self.command, |p| p.1)
    }

    /// Advances by `dt` seconds; a command taking effect within the step does so at its time.
    pub fn step(&mut self, dt: f64) {
        let end = self.time_s + dt;
        let mut t = self.time_s;
        while let Some(&(at, q)) = self.pending.front() {
            if at > end {
                break;
            }
            if at > t {
                self.integrate(at - t);
                t = at;
            }
            self.pending.pop_front();
            self.apply(q);
        }
        if end > t {
            self.integrate(end - t);
        }
        self.time_s = end;
        let e = &self.effects;
        // Thermal growth changes the geometry slowly; rebuild it every 0.1 s.
        if self.time_s - self.rebuilt_at_s >= 0.1 && e.thermal_rise_k > 0.0 {
            self.rebuilt_at_s = self.time_s;
            let rise = e.thermal_rise_k * (1.0 - (-self.time_s / e.thermal_tau_s).exp());
            let mut errs = self.errors.clone();
            for j in [3u8, 4] {
                let id = ParamId::joint(j, ParamKind::A);
                let nominal_a = self.robot.joints[j as usize - 1].a_mm;
                errs.set(id, self.errors.get(id) + nominal_a * e.expansion_per_k * rise);
            }
            if let Ok(k) = Kinematics::new(&self.robot, &self.frames, &errs) {
                self.truth = k;
            }
        }
    }

    /// The servo over `h` seconds: first order towards the command, velocity-limited.
    fn integrate(&mut self, h: f64) {
        let e = &self.effects;
        // Exact for a first-order lag over the interval, whatever its length.
        let alpha = if e.servo_tau_s > 0.0 { -(-h / e.servo_tau_s).exp_m1() } else { 1.0 };
        let mut v = (self.command - self.q) * (alpha / h);
        let m = v.amax();
        if m > e.max_velocity_rad_s {
            v *= e.max_velocity_rad_s / m;
        }
        self.q += v * h;
        self.qd = v;
    }

    /// The joints the links really sit at: servo position, gravity deflection, repeatability.
    pub fn true_joints(&self) -> SVector<f64, 6> {
        let (q2, q23) = (self.q[1], self.q[1] + self.q[2]);
        // Gravity torque shapes: largest with the arm (and forearm) horizontal.
        let h2 = (0.55 * q2.cos() + 0.45 * q23.cos()).abs();
        let h3 = q23.cos().abs();
        let mut q = self.q + self.offset;
        q[1] -= self.effects.compliance_j2_rad * h2 * q2.cos().signum();
        q[2] -= self.effects.compliance_j3_rad * h3 * q23.cos().signum();
        q
    }

    /// Encoder readings (rad).
    pub fn joints(&self) -> SVector<f64, 6> {
        self.q
    }

    /// Joint velocities (rad/s).
    pub fn velocities(&self) -> SVector<f64, 6> {
        self.qd
    }

    /// True marker pose in the tracker frame.
    pub fn tracker_from_marker(&self) -> Pose {
        self.truth.tracker_from_marker(&self.true_joints())
    }

    /// True tool pose in the tracker frame.
    pub fn tracker_from_tool(&self) -> Pose {
        self.truth.tracker_from_tool(&self.true_joints())
    }

    /// Seconds simulated.
    pub fn time_s(&self) -> f64 {
        self.time_s
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use truepose_model::builtin;

    #[test]
    fn servo_settles_and_compliance_moves_the_tool_a_few_tenths() {
        let robot = builtin::ur10();
        let frames = NominalFrames::paper();
        let e = crate::paper_errors(6);
        let q0 = SVector::<f64, 6>::from([0.0, -0.2, 0.1, -1.5, 1.5, 0.0]);
        let effects = crate::VirtualCellSpec::embedded().effects;
        let mut stiff = VirtualRobot::new(&robot, &frames, &e, effects.geometric_only(), q0, 1).unwrap();
        let mut soft = VirtualRobot::new(
            &robot,
            &frames,
            &e,
            NonGeometric { thermal_rise_k: 0.0, repeatability_rad: 0.0, ..effects },
            q0,
            1,
        )
        .unwrap();
        let target = q0 + SVector::repeat(0.05);
        for r in [&mut stiff, &mut soft] {
            r.command(target);
            for _ in 0..500 {
                r.step(0.002);
            }
            assert!((r.joints() - target).amax() < 1e-9);
        }
        let sag = (stiff.tracker_from_tool().translation.vector - soft.tracker_from_tool().translation.vector).norm();
        assert!((0.25..0.8).contains(&sag), "sag {sag} mm");
    }
}

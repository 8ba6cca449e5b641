//! The virtual robot's non-geometric behaviour, which no geometric calibration removes:
//! gravity-dependent compliance of joints 2 and 3, slow thermal growth of the two long links,
//! repeatability noise, lost motion (backlash) in every joint, and a servo with a dead time, a
//! first-order or a second-order (underdamped: it overshoots) response and a velocity limit.
//!
//! Joint readings (what the encoders report) are the servo's (motor-side) positions, quantised to
//! the encoder's resolution; the output side trails them by up to half the lost motion, on the
//! side the joint last moved from (a play model), and the links deflect under gravity, so the true
//! pose is the geometric truth evaluated at the output joints, deflected, with thermally grown
//! links. Units: rad, mm, s.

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
    /// Servo damping ratio ζ: 0 for a first-order servo (time constant `servo_tau_s`), otherwise
    /// a second-order one with natural frequency 1/`servo_tau_s` (below 1 it overshoots a step
    /// by exp(−πζ/√(1−ζ²)); it follows a ramp 2ζ·τ behind).
    #[serde(default)]
    pub servo_damping: f64,
    /// Joint velocity limit (rad/s).
    pub max_velocity_rad_s: f64,
    /// Per-joint factors on the servo's time constant (the heavy base joints slower than the
    /// wrist): unequal joint dynamics take a straight line off itself in proportion to the speed.
    #[serde(default = "unit_scales")]
    pub servo_tau_scale: [f64; 6],
    /// Lost motion of every joint (rad, full width): the output trails the motor by half of it
    /// on the side the joint last moved from.
    #[serde(default)]
    pub backlash_rad: f64,
    /// Encoder resolution (rad; 0: exact readings).
    #[serde(default)]
    pub encoder_resolution_rad: f64,
    /// Structural vibration: the natural frequency of every joint's output against its motor
    /// (Hz; 0: none) …
    #[serde(default)]
    pub vibration_hz: f64,
    /// … its damping ratio …
    #[serde(default)]
    pub vibration_damping: f64,
    /// … and the share of the motor's acceleration that excites it (a base-excited oscillator:
    /// a steady acceleration a deflects the output by gain·a/ω², a velocity step rings).
    #[serde(default)]
    pub vibration_gain: f64,
}

impl NonGeometric {
    /// The same servo without the effects a geometric model cannot hold: no compliance, no
    /// thermal growth, perfect repeatability.
    pub fn geometric_only(self) -> Self {
        Self { compliance_j2_rad: 0.0, compliance_j3_rad: 0.0, thermal_rise_k: 0.0, repeatability_rad: 0.0, ..self }
    }
}

fn unit_scales() -> [f64; 6] {
    [1.0; 6]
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
    /// Output side of the joints (behind `q` by up to half the lost motion).
    out: SVector<f64, 6>,
    /// Structural vibration of the output side (rad) and its rate (rad/s).
    vib: SVector<f64, 6>,
    vib_d: SVector<f64, 6>,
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
            out: q0,
            vib: SVector::zeros(),
            vib_d: SVector::zeros(),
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

    /// The servo over `h` seconds: first or second order towards the command, velocity-limited;
    /// the output side follows through the lost motion.
    fn integrate(&mut self, h: f64) {
        let e = self.effects;
        let tau = SVector::<f64, 6>::from_fn(|j, _| e.servo_tau_s * e.servo_tau_scale[j]);
        if e.servo_damping > 0.0 && e.servo_tau_s > 0.0 {
            // Second order, in sub-steps short against the fastest natural period (semi-implicit
            // Euler).
            let wn = tau.map(|t| 1.0 / t);
            let n = (h * wn.max() * 40.0).ceil().clamp(1.0, 10_000.0);
            let dt = h / n;
            for _ in 0..n as usize {
                let a = SVector::<f64, 6>::from_fn(|j, _| {
                    (self.command[j] - self.q[j]) * wn[j] * wn[j] - self.qd[j] * 2.0 * e.servo_damping * wn[j]
                });
                let before = self.qd;
                self.qd += a * dt;
                let m = self.qd.amax();
                if m > e.max_velocity_rad_s {
                    self.qd *= e.max_velocity_rad_s / m;
                }
                self.q += self.qd * dt;
                self.take_up_play();
                self.vibrate(self.qd - before, dt);
            }
            return;
        }
        // Exact for a first-order lag over the interval, whatever its length.
        let alpha = tau.map(|t| if t > 0.0 { -(-h / t).exp_m1() } else { 1.0 });
        let mut v = (self.command - self.q).component_mul(&alpha) / h;
        let m = v.amax();
        if m > e.max_velocity_rad_s {
            v *= e.max_velocity_rad_s / m;
        }
        self.q += v * h;
        let dv = v - self.qd;
        self.qd = v;
        self.take_up_play();
        self.vibrate(dv, h);
    }

    /// The output's vibration over `h` seconds in which the motor's velocity changed by `dv`:
    /// the change kicks the oscillator (base excitation), which then rings freely (semi-implicit
    /// Euler in steps short against its period).
    fn vibrate(&mut self, dv: SVector<f64, 6>, h: f64) {
        let e = &self.effects;
        if !(e.vibration_hz > 0.0 && e.vibration_gain > 0.0) {
            return;
        }
        let w = std::f64::consts::TAU * e.vibration_hz;
        self.vib_d -= dv * e.vibration_gain;
        let n = (h * w * 40.0).ceil().clamp(1.0, 10_000.0);
        let dt = h / n;
        for _ in 0..n as usize {
            self.vib_d -= (self.vib * (w * w) + self.vib_d * (2.0 * e.vibration_damping * w)) * dt;
            self.vib += self.vib_d * dt;
        }
    }

    /// The output side moves only once the motor has taken up the play.
    fn take_up_play(&mut self) {
        let half = 0.5 * self.effects.backlash_rad;
        for j in 0..6 {
            let d = self.q[j] - self.out[j];
            if d > half {
                self.out[j] = self.q[j] - half;
            } else if d < -half {
                self.out[j] = self.q[j] + half;
            }
        }
    }

    /// The joints the links really sit at: the output side, gravity deflection, repeatability.
    pub fn true_joints(&self) -> SVector<f64, 6> {
        let (q2, q23) = (self.out[1], self.out[1] + self.out[2]);
        // Gravity torque shapes: largest with the arm (and forearm) horizontal.
        let h2 = (0.55 * q2.cos() + 0.45 * q23.cos()).abs();
        let h3 = q23.cos().abs();
        let mut q = self.out + self.vib + self.offset;
        q[1] -= self.effects.compliance_j2_rad * h2 * q2.cos().signum();
        q[2] -= self.effects.compliance_j3_rad * h3 * q23.cos().signum();
        q
    }

    /// Encoder readings (rad): the motor side, quantised to the encoder's resolution.
    pub fn joints(&self) -> SVector<f64, 6> {
        let r = self.effects.encoder_resolution_rad;
        if r > 0.0 { self.q.map(|v| (v / r).round() * r) } else { self.q }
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
        let effects = crate::VirtualCellSpec::embedded_preset("ideal").effects;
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

    fn bare(effects: NonGeometric, q0: SVector<f64, 6>) -> VirtualRobot {
        let (robot, frames) = (builtin::ur10(), NominalFrames::paper());
        VirtualRobot::new(&robot, &frames, &crate::paper_errors(6), effects, q0, 1).unwrap()
    }

    fn settle(r: &mut VirtualRobot, q: SVector<f64, 6>) {
        r.command(q);
        for _ in 0..1000 {
            r.step(0.002);
        }
    }

    /// Backlash: the same command reached from below and from above leaves the output joints a
    /// full lost motion apart (the encoders read the same); reached from the same side twice,
    /// they coincide. (With an underdamped servo the last motion is the overshoot's return: the
    /// sides swap, and the undershoot that follows takes back part of the play.)
    #[test]
    fn backlash_depends_on_the_approach() {
        let effects = NonGeometric {
            backlash_rad: 50e-6,
            servo_tau_s: 0.015,
            ..crate::VirtualCellSpec::embedded_preset("ideal").effects.geometric_only()
        };
        let q0 = SVector::<f64, 6>::from([0.0, -1.2, 1.2, -1.5, -1.5, 0.0]);
        let target = q0 + SVector::repeat(0.01);
        let mut r = bare(effects, q0);
        settle(&mut r, target - SVector::repeat(0.01));
        settle(&mut r, target);
        let from_below = r.true_joints();
        settle(&mut r, target + SVector::repeat(0.01));
        settle(&mut r, target);
        let from_above = r.true_joints();
        let d = from_above - from_below;
        assert!(d.iter().all(|v| (v - 50e-6).abs() < 2e-6), "{d}");
        assert!((r.joints() - target).amax() < 1e-7);
        settle(&mut r, target + SVector::repeat(0.02));
        settle(&mut r, target);
        assert!((r.true_joints() - from_above).amax() < 2e-6);
    }

    /// The second-order servo overshoots a step by exp(−πζ/√(1−ζ²)) (4.6 % at ζ = 0.7) and
    /// settles; the encoder reading is quantised.
    #[test]
    fn second_order_servo_overshoots_and_settles() {
        let effects = NonGeometric {
            servo_damping: 0.7,
            servo_tau_s: 0.015,
            encoder_resolution_rad: 1e-5,
            ..crate::VirtualCellSpec::embedded_preset("ideal").effects.geometric_only()
        };
        let q0 = SVector::<f64, 6>::from([0.0, -1.2, 1.2, -1.5, -1.5, 0.0]);
        let mut r = bare(effects, q0);
        r.command(q0 + SVector::repeat(0.02));
        let mut peak = 0.0f64;
        for _ in 0..500 {
            r.step(0.002);
            peak = peak.max(r.q[0] - q0[0]);
        }
        let overshoot = peak / 0.02 - 1.0;
        assert!((overshoot - 0.046).abs() < 0.005, "overshoot {overshoot}");
        assert!((r.q[0] - q0[0] - 0.02).abs() < 1e-9);
        let j = r.joints()[0];
        assert!(((j / 1e-5).round() * 1e-5 - j).abs() < 1e-15);
    }

    /// Structural vibration: a steady acceleration deflects the output by gain·a/ω² (the encoders
    /// do not see it), and the ringing after the move dies away.
    #[test]
    fn vibration_deflects_under_acceleration_and_rings_down() {
        let effects = NonGeometric {
            vibration_hz: 10.0,
            vibration_damping: 0.1,
            vibration_gain: 0.5,
            max_velocity_rad_s: 100.0,
            ..crate::VirtualCellSpec::embedded_preset("ideal").effects.geometric_only()
        };
        let q0 = SVector::<f64, 6>::from([0.0, -1.2, 1.2, -1.5, -1.5, 0.0]);
        let mut r = bare(effects, q0);
        // A constant acceleration of 2 rad/s² on every joint, commanded as a ramp of the goal.
        let (a, w) = (2.0, std::f64::consts::TAU * 10.0);
        let mut peak = 0.0f64;
        for k in 1..=400 {
            let t = k as f64 * 0.001;
            r.command(q0 + SVector::repeat(0.5 * a * t * t));
            r.step(0.001);
            if k > 300 {
                peak = peak.max((r.true_joints() - r.out).amax());
            }
        }
        let steady = 0.5 * a / (w * w);
        assert!((r.vib[0] + steady).abs() < 0.3 * steady, "deflection {} vs {}", r.vib[0], -steady);
        assert!(peak < 2.0 * steady + 1e-6);
        let q = r.joints();
        r.command(q);
        for _ in 0..3000 {
            r.step(0.001);
        }
        assert!(r.vib.amax() < 1e-3 * steady, "{}", r.vib.amax());
    }
}

//! The loop's inputs, taken as they arrive: joint states through the robot link, tracker samples,
//! streamed targets; and the tracker samples' stamps for the telemetry, handed over after the send.

use crate::control::Controller;
use crate::link::RobotLink;
use crate::report::{Outcome, StreamError};
use crate::telemetry::Record;
use crossbeam::channel::{Sender, TrySendError};
use truepose_bus::{Subscriber, Target, TrackerSample};

/// The loop's inputs: joint states, tracker samples and (streamed programs) targets, with what
/// arrived since the cycle's last [`Inputs::take_cycle`].
pub(super) struct Inputs<'s> {
    /// Telemetry: one record per tracker sample taken.
    pub(super) tx: &'s Sender<Record>,
    /// Records the channel refused.
    pub(super) dropped: u64,
    /// Tracker samples taken and not yet handed to the telemetry: (exposure → bus, bus → input).
    pub(super) sample_records: [(u64, u64); 32],
    pub(super) pending_samples: usize,
    pub(super) tracker: &'s Subscriber<TrackerSample>,
    pub(super) targets: Option<&'s Subscriber<Target>>,
    pub(super) next_target: u64,
    pub(super) program_id: u64,
    pub(super) started_ns: u64,
    pub(super) got_state: bool,
    pub(super) newest_state_ns: u64,
    pub(super) newest_age_ns: u64,
}

impl Inputs<'_> {
    /// Hands everything that arrived to the controller; returns whether anything did.
    ///
    /// # Real-time
    /// Non-blocking, allocation-free.
    pub(super) fn read(
        &mut self,
        ctl: &mut Controller<'_>,
        link: &mut dyn RobotLink,
        now: u64,
    ) -> Result<bool, Outcome> {
        let mut got = false;
        let (got_state, newest) = (&mut self.got_state, &mut self.newest_state_ns);
        link.poll(&mut |t, q, qd| {
            // Only a state the validator accepts keeps the robot alive (a stream of NaN states
            // times out like silence).
            if ctl.on_joint_state(t, q, qd) {
                *got_state = true;
                *newest = t;
            }
            got = true;
        })
        .map_err(Outcome::RobotLink)?;
        if let Some(sub) = self.targets {
            got |= take_targets(ctl, sub, &mut self.next_target, &mut self.program_id, self.started_ns)
                .map_err(Outcome::TargetsStream)?;
        }
        // Every sample goes to the controller, which validates and counts it.
        while let Ok(Some(s)) = self.tracker.try_recv() {
            // Received now, not at the poll's start `now`: a sample published in between (the
            // robot link's poll, a descheduled process) would otherwise seem to arrive before it
            // was published, and prove the tracker's clock further ahead than it is.
            let received = truepose_bus::now_ns().max(now);
            ctl.on_tracker(&s, received);
            self.newest_age_ns = now.saturating_sub(s.exposure_ns);
            // Stamps out of order (a forged or foreign clock) record nothing for that stage.
            let ordered = |a: u64, b: u64| if a > 0 && b >= a { b - a } else { 0 };
            // A sample published after `now` was taken (between the poll's start and here) is
            // stamped when it was taken: never dropped from the stage (the fastest deliveries).
            let taken = if s.publish_ns > now { received } else { now };
            let rec = (ordered(s.exposure_ns, s.publish_ns), ordered(s.publish_ns, taken));
            if self.pending_samples < self.sample_records.len() {
                self.sample_records[self.pending_samples] = rec;
                self.pending_samples += 1;
            } else {
                self.send_sample(rec); // a burst larger than the room: now rather than never
            }
            got = true;
        }
        Ok(got)
    }

    fn send_sample(&mut self, (to_bus_ns, to_input_ns): (u64, u64)) {
        if let Err(TrySendError::Full(_)) = self.tx.try_send(Record::Sample { to_bus_ns, to_input_ns }) {
            self.dropped += 1;
        }
    }

    /// Hands the samples' stamps taken since the last call to the telemetry (after the send: off
    /// the command's latency).
    pub(super) fn flush_samples(&mut self) {
        for i in 0..self.pending_samples {
            self.send_sample(self.sample_records[i]);
        }
        self.pending_samples = 0;
    }

    /// Connects the subscribers to publishers that joined.
    pub(super) fn connect(&self) {
        self.tracker.connect();
        if let Some(t) = self.targets {
            t.connect();
        }
    }

    /// (a joint state arrived, the newest state's stamp, the newest tracker sample's age) since
    /// the last call.
    pub(super) fn take_cycle(&mut self) -> (bool, u64, u64) {
        let r = (self.got_state, self.newest_state_ns, self.newest_age_ns);
        (self.got_state, self.newest_state_ns, self.newest_age_ns) = (false, 0, 0);
        r
    }
}

/// Moves every streamed target that has arrived into the controller's program; returns whether any did.
fn take_targets(
    ctl: &mut Controller<'_>,
    sub: &Subscriber<Target>,
    next: &mut u64,
    program_id: &mut u64,
    started_ns: u64,
) -> Result<bool, StreamError> {
    let mut got = false;
    while let Some(t) = sub.try_recv().map_err(StreamError::Bus)? {
        if *next == 0 {
            if t.program_id < started_ns || t.index != 0 {
                continue; // the history of a program sent before this run
            }
            *program_id = t.program_id;
        } else if t.program_id != *program_id {
            return Err(StreamError::Foreign(t.index));
        }
        if t.index != *next {
            return Err(StreamError::Lost { got: t.index, after: *next - 1 });
        }
        truepose_bus::validate::target(&t).map_err(|_| StreamError::NotAPose(t.index))?;
        let pose = truepose_model::pose::pose_from_wxyz(t.position_mm, t.quaternion);
        ctl.push_target(pose, t.flags & Target::LAST != 0)
            .map_err(|error| StreamError::Push { target: t.index, error })?;
        *next += 1;
        got = true;
    }
    Ok(got)
}

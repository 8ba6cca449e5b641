//! The latency stages the loop measures, each into an HDR histogram and (with `run --hdr-dir`)
//! a per-second HdrHistogram interval log of its own: the standard text format (`.hlog`, V2
//! compressed histograms, base64), values in nanoseconds, readable by the Java, Python and Rust
//! implementations' log readers.

use hdrhistogram::Histogram;
use hdrhistogram::serialization::{Serializer, V2DeflateSerializer};
use serde::{Deserialize, Serialize};

/// One latency stage of the loop. Values are recorded in ns.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Stage {
    /// Tracker: exposure → sample published on the bus (the tracker's own latency), per sample.
    ExposureToBus,
    /// Sample published on the bus → taken by the controller, per sample.
    BusToInput,
    /// Tracker exposure → sample taken by the controller, per sample.
    ExposureToInput,
    /// Intended cycle start (the deadline; the robot's state when the robot paces the loop) →
    /// command sent, per cycle, corrected for coordinated omission (a late cycle also records the
    /// cycles it held up).
    DeadlineToCommand,
    /// Wake-up → command sent, per cycle (the loop's own compute: inputs, tick, send).
    Compute,
    /// Newest robot state → command sent, per cycle with a command.
    StateToCommand,
    /// Exposure of the newest tracker sample used → command sent, per cycle that used one.
    ExposureToCommand,
    /// |actual − nominal| cycle period, per cycle.
    PeriodJitter,
}

impl Stage {
    /// Every stage, in the order of the data path.
    pub const ALL: [Stage; 8] = [
        Stage::ExposureToBus,
        Stage::BusToInput,
        Stage::ExposureToInput,
        Stage::DeadlineToCommand,
        Stage::Compute,
        Stage::StateToCommand,
        Stage::ExposureToCommand,
        Stage::PeriodJitter,
    ];

    /// Index into [`Stage::ALL`].
    pub fn index(self) -> usize {
        self as usize
    }

    /// Stable snake_case name (file stem of its interval log, JSON key).
    pub fn name(self) -> &'static str {
        match self {
            Stage::ExposureToBus => "exposure_to_bus",
            Stage::BusToInput => "bus_to_input",
            Stage::ExposureToInput => "exposure_to_input",
            Stage::DeadlineToCommand => "deadline_to_command",
            Stage::Compute => "compute",
            Stage::StateToCommand => "state_to_command",
            Stage::ExposureToCommand => "exposure_to_command",
            Stage::PeriodJitter => "period_jitter",
        }
    }

    /// The stage by its [`Stage::name`].
    pub fn from_name(s: &str) -> Option<Stage> {
        Stage::ALL.into_iter().find(|x| x.name() == s)
    }

    /// What it measures, in words.
    pub fn describe(self) -> &'static str {
        match self {
            Stage::ExposureToBus => "tracker exposure → sample on the bus (the tracker's latency)",
            Stage::BusToInput => "sample on the bus → controller input",
            Stage::ExposureToInput => "tracker exposure → controller input",
            Stage::DeadlineToCommand => "intended cycle start → command sent (coordinated-omission corrected)",
            Stage::Compute => "wake-up → command sent (the loop's compute)",
            Stage::StateToCommand => "robot state → command sent",
            Stage::ExposureToCommand => "exposure of the sample used → command sent",
            Stage::PeriodJitter => "cycle period − nominal (absolute)",
        }
    }
}

/// A histogram for 1 ns … 60 s at 3 significant digits (fixed bounds: recording never allocates).
pub fn histogram() -> Histogram<u64> {
    Histogram::<u64>::new_with_bounds(1, 60_000_000_000, 3)
        .unwrap_or_else(|_| Histogram::new(3).unwrap_or_else(|_| unreachable!("3 significant digits are valid")))
}

/// An interval log being written: the header, then one line per interval.
pub struct IntervalLog {
    text: Vec<u8>,
    serializer: V2DeflateSerializer,
    scratch: Vec<u8>,
    max_value_divisor: f64,
}

impl std::fmt::Debug for IntervalLog {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("IntervalLog").field("bytes", &self.text.len()).finish()
    }
}

impl IntervalLog {
    /// A log starting at `start` with `comment` in its header; the `Interval_Max` column is the
    /// max divided by `max_value_divisor` (1000: µs for ns values).
    pub fn new(start: std::time::SystemTime, comment: &str, max_value_divisor: f64) -> Self {
        use hdrhistogram::serialization::interval_log::IntervalLogWriterBuilder;
        let mut text = Vec::new();
        let mut serializer = V2DeflateSerializer::new();
        // The header as the crate writes it (comment, StartTime, MaxValueDivisor).
        let _ = IntervalLogWriterBuilder::new()
            .add_comment(comment)
            .with_start_time(start)
            .with_max_value_divisor(max_value_divisor)
            .begin_log_with(&mut text, &mut serializer);
        text.extend_from_slice(
            b"\"StartTimestamp\",\"Interval_Length\",\"Interval_Max\",\"Interval_Compressed_Histogram\"\n",
        );
        Self { text, serializer, scratch: Vec::new(), max_value_divisor }
    }

    /// Appends one interval: `start` (offset from the log's start) and `length`, with an
    /// optional tag.
    pub fn push(
        &mut self,
        h: &Histogram<u64>,
        start: std::time::Duration,
        length: std::time::Duration,
        tag: Option<&str>,
    ) -> std::io::Result<()> {
        use base64::Engine as _;
        self.scratch.clear();
        self.serializer.serialize(h, &mut self.scratch).map_err(|e| std::io::Error::other(format!("{e:?}")))?;
        let tag = tag.map_or(String::new(), |t| format!("Tag={t},"));
        let line = format!(
            "{tag}{:.3},{:.3},{:.3},{}\n",
            start.as_secs_f64(),
            length.as_secs_f64(),
            h.max() as f64 / self.max_value_divisor,
            base64::engine::general_purpose::STANDARD.encode(&self.scratch)
        );
        self.text.extend_from_slice(line.as_bytes());
        Ok(())
    }

    /// The log's text.
    pub fn into_bytes(self) -> Vec<u8> {
        self.text
    }
}

/// Reads an interval log: every interval histogram, summed, and the number of intervals.
/// Refuses a log with no interval or an interval that does not decode.
pub fn read_interval_log(text: &[u8]) -> Result<(Histogram<u64>, usize), String> {
    use base64::Engine as _;
    use hdrhistogram::serialization::Deserializer;
    use hdrhistogram::serialization::interval_log::{IntervalLogIterator, LogEntry};
    let mut total = histogram();
    let mut n = 0usize;
    let mut de = Deserializer::new();
    for entry in IntervalLogIterator::new(text) {
        match entry.map_err(|e| format!("not an interval log ({e:?})"))? {
            LogEntry::Interval(ilh) => {
                let bytes = base64::engine::general_purpose::STANDARD
                    .decode(ilh.encoded_histogram())
                    .map_err(|e| format!("interval {}: not base64 ({e})", n + 1))?;
                let h: Histogram<u64> = de
                    .deserialize(&mut bytes.as_slice())
                    .map_err(|e| format!("interval {}: not a histogram ({e:?})", n + 1))?;
                total.add(&h).map_err(|e| format!("interval {}: {e:?}", n + 1))?;
                n += 1;
            }
            LogEntry::StartTime(_) | LogEntry::BaseTime(_) => {}
        }
    }
    if n == 0 {
        return Err("no interval in the log".into());
    }
    Ok((total, n))
}

//! Telemetry off the hot path: the loop sends one fixed-size [`TickRecord`] per tick over a
//! bounded crossbeam channel (no allocation); a writer thread appends JSON lines (flushed per
//! record, so a killed process leaves a readable file) and keeps HdrHistograms, summarised
//! at exit as a table and as JSON. Route plans go over the same channel in the planner's own
//! buffer (moved, not copied) to a second JSON-lines file (`--plans`).

use std::io::Write;
use std::path::PathBuf;
use std::thread::JoinHandle;

use crossbeam_channel::{bounded, Receiver, Sender, TrySendError};
use hdrhistogram::Histogram;
use serde::Serialize;

use e2enav_msgs::wire::CommandStatus;

/// One tick, as the loop saw it. Times are nanoseconds.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct TickRecord {
    pub tick: u64,
    /// "scan" (a new scan triggered it) or "watchdog"/"deadline".
    pub trigger: &'static str,
    pub deadline_ns: u64,
    pub wake_ns: u64,
    /// Wake time minus the deadline (deadline ticks) or minus the scan's arrival notification.
    pub wake_lateness_ns: u64,
    pub scan_seq: u64,
    pub scans_skipped: u64,
    pub overruns: u64,
    pub scan_age_ns: u64,
    pub odom_age_ns: u64,
    pub goal_id: u64,
    pub invalid_beams: u32,
    pub preprocess_ns: u64,
    pub inference_ns: u64,
    pub guard_ns: u64,
    /// Wake → command published.
    pub compute_ns: u64,
    /// Scan stamp → command published (real-time clock only; 0 in lockstep).
    pub scan_to_cmd_ns: u64,
    /// Planning time of a route plan that arrived this tick (0: none).
    pub plan_ns: u64,
    /// A warm-up run of the policy preceded this tick (`realtime.prewarm_lead_ms`).
    pub prewarmed: bool,
    /// The goal the policy got, robot frame (the route layer's subgoal, or the goal).
    pub policy_goal: [f64; 3],
    /// The same in the odom frame (`e2enav_msgs::files::SubgoalLine`).
    pub policy_goal_odom: [f64; 3],
    pub policy_v: f64,
    pub policy_w: f64,
    pub v: f64,
    pub w: f64,
    pub status: &'static str,
    /// Guard stages that changed the policy's command (`GuardStage` bits, as on the wire).
    pub changed_by: u32,
    pub source: &'static str,
}

/// What the writer thread receives. A tick record stays inline: boxing it would allocate on
/// every tick.
#[allow(clippy::large_enum_variant)]
enum Message {
    Tick(TickRecord),
    /// A path the route layer adopted on `tick` (the planner's buffer).
    Plan { tick: u64, goal_id: u64, points: Vec<[f64; 2]> },
}

/// The loop's end of the telemetry channel.
pub struct TelemetrySink {
    tx: Option<Sender<Message>>,
    pub dropped: u64,
    handle: Option<JoinHandle<std::io::Result<Summary>>>,
}

/// Histograms summary.
#[derive(Debug, Clone, Serialize, serde::Deserialize, Default)]
pub struct Summary {
    pub ticks: u64,
    /// Ticks a new scan triggered (the others are watchdog or deadline ticks).
    #[serde(default)]
    pub scan_ticks: u64,
    pub dropped_records: u64,
    pub overruns: u64,
    pub scans_skipped: u64,
    pub metrics: Vec<MetricSummary>,
    pub statuses: Vec<(String, u64)>,
}

#[derive(Debug, Clone, Serialize, serde::Deserialize)]
pub struct MetricSummary {
    pub name: String,
    pub count: u64,
    pub p50_us: f64,
    pub p99_us: f64,
    pub p999_us: f64,
    pub max_us: f64,
}

const METRICS: [&str; 9] = ["compute", "preprocess", "inference", "guard", "scan_to_cmd", "wake_lateness", "scan_age", "odom_age", "plan"];

fn values(r: &TickRecord) -> [u64; 9] {
    [r.compute_ns, r.preprocess_ns, r.inference_ns, r.guard_ns, r.scan_to_cmd_ns, r.wake_lateness_ns, r.scan_age_ns, r.odom_age_ns, r.plan_ns]
}

impl TelemetrySink {
    /// Start the writer thread. `records`: JSON-lines path (None = histograms only);
    /// `plans`: JSON-lines path for the route layer's plans (None = not written).
    pub fn start(records: Option<PathBuf>, plans: Option<PathBuf>) -> std::io::Result<Self> {
        let (tx, rx) = bounded::<Message>(4096);
        let create = |p: &Option<PathBuf>| -> std::io::Result<Option<std::io::BufWriter<std::fs::File>>> {
            let Some(p) = p else { return Ok(None) };
            if let Some(dir) = p.parent() {
                std::fs::create_dir_all(dir)?;
            }
            Ok(Some(std::io::BufWriter::new(std::fs::File::create(p)?)))
        };
        let (mut file, mut plan_file) = (create(&records)?, create(&plans)?);
        let handle = std::thread::Builder::new().name("telemetry".into()).spawn(move || writer(rx, file.as_mut(), plan_file.as_mut()))?;
        Ok(Self { tx: Some(tx), dropped: 0, handle: Some(handle) })
    }

    /// Hand a record to the writer; never blocks, never allocates. A full channel drops the
    /// record and counts it (reported in the summary).
    pub fn send(&mut self, r: TickRecord) {
        self.push(Message::Tick(r));
    }

    /// Hand a plan's points to the writer (moved: no allocation, never blocks; dropped and
    /// counted like a record when the channel is full).
    pub fn send_plan(&mut self, tick: u64, goal_id: u64, points: Vec<[f64; 2]>) {
        self.push(Message::Plan { tick, goal_id, points });
    }

    fn push(&mut self, m: Message) {
        if let Some(tx) = &self.tx {
            match tx.try_send(m) {
                Ok(()) => {}
                Err(TrySendError::Full(_)) | Err(TrySendError::Disconnected(_)) => self.dropped += 1,
            }
        }
    }

    /// Close the channel, wait for the writer to flush, return the summary.
    pub fn finish(mut self) -> std::io::Result<Summary> {
        self.tx.take();
        let mut s = self.handle.take().expect("finish once").join().map_err(|_| std::io::Error::other("telemetry writer panicked"))??;
        s.dropped_records = self.dropped;
        Ok(s)
    }
}

/// `points` thinned to about `spacing` apart along the path, both ends kept, to the millimetre.
fn thinned(points: &[[f64; 2]], spacing: f64) -> Vec<[f64; 2]> {
    let mm = |p: [f64; 2]| [(p[0] * 1e3).round() / 1e3, (p[1] * 1e3).round() / 1e3];
    let mut out: Vec<[f64; 2]> = points.first().map(|&p| vec![mm(p)]).unwrap_or_default();
    let mut along = 0.0;
    for (i, w) in points.windows(2).enumerate() {
        along += (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]);
        if along >= spacing - 1e-9 || i + 2 == points.len() {
            out.push(mm(w[1]));
            along = 0.0;
        }
    }
    out
}

type Out<'a> = Option<&'a mut std::io::BufWriter<std::fs::File>>;

fn writer(rx: Receiver<Message>, mut file: Out, mut plan_file: Out) -> std::io::Result<Summary> {
    let mut hists: Vec<Histogram<u64>> = METRICS.iter().map(|_| Histogram::new_with_bounds(1, 3_600_000_000_000, 3).expect("valid bounds")).collect();
    let mut statuses: Vec<u64> = vec![0; CommandStatus::ALL.len()];
    let mut s = Summary::default();
    for m in rx.iter() {
        let r = match m {
            Message::Tick(r) => r,
            Message::Plan { tick, goal_id, points } => {
                if let Some(f) = plan_file.as_mut() {
                    let line = e2enav_msgs::files::PlanLine { tick, goal_id, points: thinned(&points, e2enav_msgs::files::PLAN_POINT_SPACING_M) };
                    serde_json::to_writer(&mut **f, &line)?;
                    f.write_all(b"\n")?;
                    f.flush()?;
                }
                continue;
            }
        };
        s.ticks += 1;
        if r.trigger == "scan" {
            s.scan_ticks += 1;
        }
        s.overruns = r.overruns;
        s.scans_skipped += r.scans_skipped;
        for ((h, v), name) in hists.iter_mut().zip(values(&r)).zip(METRICS) {
            // Latency needs a real-time stamp; skip zeros that mean "not measured".
            if (name == "scan_to_cmd" || name == "plan") && v == 0 {
                continue;
            }
            // Ages of inputs that never arrived are not ages.
            if v >= u64::MAX / 4 {
                continue;
            }
            // Before the first scan the watchdog only marks time (its deadline is arbitrary and the
            // command is `no_goal`); its timer overshoot is not the lateness of a control tick.
            if name == "wake_lateness" && r.trigger == "watchdog" && r.scan_seq == 0 {
                continue;
            }
            h.saturating_record(v.max(1));
        }
        if let Some(i) = CommandStatus::ALL.iter().position(|c| c.name() == r.status) {
            statuses[i] += 1;
        }
        if let Some(f) = file.as_mut() {
            serde_json::to_writer(&mut **f, &r)?;
            f.write_all(b"\n")?;
            f.flush()?;
        }
    }
    s.metrics = METRICS
        .iter()
        .zip(&hists)
        .map(|(name, h)| MetricSummary {
            name: name.to_string(),
            count: h.len(),
            p50_us: h.value_at_quantile(0.5) as f64 / 1e3,
            p99_us: h.value_at_quantile(0.99) as f64 / 1e3,
            p999_us: h.value_at_quantile(0.999) as f64 / 1e3,
            max_us: h.max() as f64 / 1e3,
        })
        .collect();
    s.statuses = CommandStatus::ALL.iter().zip(statuses).filter(|(_, n)| *n > 0).map(|(c, n)| (c.name().to_string(), n)).collect();
    Ok(s)
}

impl Summary {
    /// Human-readable table.
    pub fn table(&self) -> String {
        let mut out = format!(
            "ticks {}  overruns {}  scans skipped {}  telemetry dropped {}\n{:<14} {:>8} {:>10} {:>10} {:>10} {:>10}\n",
            self.ticks, self.overruns, self.scans_skipped, self.dropped_records, "metric (µs)", "count", "p50", "p99", "p99.9", "max"
        );
        for m in &self.metrics {
            out += &format!("{:<14} {:>8} {:>10.1} {:>10.1} {:>10.1} {:>10.1}\n", m.name, m.count, m.p50_us, m.p99_us, m.p999_us, m.max_us);
        }
        out += "statuses:";
        for (name, n) in &self.statuses {
            out += &format!(" {name}={n}");
        }
        out + "\n"
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record(tick: u64, trigger: &'static str, scan_seq: u64, lateness_us: u64) -> TickRecord {
        TickRecord {
            tick,
            trigger,
            deadline_ns: 0,
            wake_ns: 0,
            wake_lateness_ns: lateness_us * 1000,
            scan_seq,
            scans_skipped: 0,
            overruns: 0,
            scan_age_ns: if scan_seq == 0 { u64::MAX / 2 } else { 1000 },
            odom_age_ns: if scan_seq == 0 { u64::MAX / 2 } else { 1000 },
            goal_id: 0,
            invalid_beams: 0,
            preprocess_ns: 1,
            inference_ns: 1,
            guard_ns: 1,
            compute_ns: 1,
            scan_to_cmd_ns: 0,
            plan_ns: 0,
            prewarmed: false,
            policy_goal: [0.0; 3],
            policy_goal_odom: [1.5, -2.0, 0.25],
            policy_v: 0.0,
            policy_w: 0.0,
            v: 0.0,
            w: 0.0,
            status: "no_goal",
            changed_by: 0,
            source: "none",
        }
    }

    #[test]
    fn start_up_watchdog_ticks_are_not_counted_as_lateness() {
        let mut sink = TelemetrySink::start(None, None).unwrap();
        sink.send(record(1, "watchdog", 0, 7400)); // before any scan: not a control tick's lateness
        sink.send(record(2, "scan", 1, 90));
        sink.send(record(3, "watchdog", 1, 5000)); // a scan went missing: counted
        let s = sink.finish().unwrap();
        let m = s.metrics.iter().find(|m| m.name == "wake_lateness").unwrap();
        assert_eq!(m.count, 2);
        assert!(m.max_us > 4900.0 && m.max_us < 5100.0, "{m:?}");
        let age = s.metrics.iter().find(|m| m.name == "scan_age").unwrap();
        assert_eq!(age.count, 2, "ages of inputs that never arrived are skipped");
        assert_eq!(s.ticks, 3);
    }

    #[test]
    fn records_and_plans_go_to_their_files_in_the_shared_formats() {
        let dir = std::env::temp_dir().join(format!("e2enav_telemetry_plans_{}", std::process::id()));
        let (records, plans) = (dir.join("t.jsonl"), dir.join("p.jsonl"));
        let mut sink = TelemetrySink::start(Some(records.clone()), Some(plans.clone())).unwrap();
        sink.send(TickRecord { goal_id: 3, ..record(1, "scan", 1, 10) });
        // A 1.2 m straight path in 5 cm cells, then a corner: thinned to 0.2 m steps.
        let mut path: Vec<[f64; 2]> = (0..=24).map(|k| [k as f64 * 0.05, 0.0]).collect();
        path.push([1.2, 0.0500001]);
        sink.send_plan(1, 3, path);
        assert_eq!(sink.finish().unwrap().ticks, 1, "plans are no ticks");
        let ticks: Vec<e2enav_msgs::files::SubgoalLine> = e2enav_msgs::files::read_json_lines(&records).unwrap();
        assert_eq!(ticks, vec![e2enav_msgs::files::SubgoalLine { tick: 1, goal_id: 3, policy_goal_odom: [1.5, -2.0, 0.25], source: "none".into() }]);
        let lines: Vec<e2enav_msgs::files::PlanLine> = e2enav_msgs::files::read_json_lines(&plans).unwrap();
        assert_eq!(lines.len(), 1);
        let xs: Vec<f64> = lines[0].points.iter().map(|p| p[0]).collect();
        assert_eq!(xs.len(), 8, "{xs:?}");
        assert!(xs.windows(2).take(6).all(|w| (w[1] - w[0] - 0.2).abs() < 0.051), "{xs:?}");
        assert_eq!((lines[0].points[0], *lines[0].points.last().unwrap()), ([0.0, 0.0], [1.2, 0.05]), "both ends, to the mm");
        let _ = std::fs::remove_dir_all(&dir);
    }
}

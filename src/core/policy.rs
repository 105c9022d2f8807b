//! Navigation policies behind one trait: the CNN and the CNN-LSTM (feature extractor once per
//! tick on the new frame, a ring of the last 8 feature vectors, the BiLSTM head on the window).
//!
//! The networks themselves are behind [`Network`]: the policies here are the sequencing logic
//! (preprocessing, window, start-up fallback, denormalisation) and never see the inference
//! engine. `ports::model` loads ONNX files into tract and hands the networks in.

use crate::core::preprocess::Preprocessor;
use crate::core::window::FeatureWindow;
use e2enav_msgs::wire::BEAMS;

/// Frames in the CNN-LSTM window.
pub const SEQ_LEN: usize = 8;
/// Features per frame.
pub const FEATURES: usize = 512;
/// LSTM hidden units per direction.
pub const HIDDEN: usize = 256;
/// Gate pre-activations per direction and frame (i, f, g, o).
pub const GATES: usize = 4 * HIDDEN;

/// A failed network run (an engine error, a caught panic): the tick stops and says so.
#[derive(Debug, Clone, thiserror::Error)]
#[error("inference failed in {model}: {message}")]
pub struct InferenceError {
    /// The network's role (`model`, `extractor`, `head`).
    pub model: &'static str,
    pub message: String,
}

/// One network with fixed input and output shapes, built once at start-up: `run` reads one
/// flat f32 slice per input, in order, and writes the flat output.
pub trait Network {
    fn run(&self, inputs: &[&[f32]], out: &mut [f32]) -> Result<(), InferenceError>;
}

/// Which model produced a command (telemetry).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Source {
    Cnn,
    CnnLstm,
    /// The CNN-LSTM's start-up fallback to the CNN (window not yet full).
    StartupCnn,
    /// The same CNN driving after a stall ([`Policy::hand_over`], `[recovery] fallback_s`).
    RecoveryCnn,
    /// The head's command blended with the start-up CNN's ([`CnnLstmPolicy::with_cnn_blend`]).
    Blend,
}

/// What CNN-LSTM does before the window holds `SEQ_LEN` real frames.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum StartupStrategy {
    /// Drive with the CNN until 8 real frames exist (needs the CNN model too).
    CnnFallback,
    /// Pad the window with copies of the oldest frame (the thesis's behaviour, situation A2).
    RepeatFirst,
}

crate::core::named_enum!(StartupStrategy { CnnFallback => "cnn_fallback", RepeatFirst => "repeat_first" });

/// How the CNN-LSTM runs its head each tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum HeadMode {
    /// One graph on the window of 8 feature vectors: every tick recomputes the input
    /// projections of the 7 frames that were already in the window.
    Full,
    /// Two graphs: `head_project` once per frame (both directions' input projections, kept in a
    /// ring beside the features), `head_recurrent` per tick (only the recurrent part).
    Split,
    /// As `Split`, with the per-tick recurrent part computed in Rust
    /// ([`crate::core::lstm_head::RecurrentHead`], weights read from `head_recurrent`'s file).
    SplitNative,
}

crate::core::named_enum!(HeadMode { Full => "full", Split => "split", SplitNative => "split_native" });

/// The head split in two networks (see [`HeadMode::Split`]).
pub struct SplitHead {
    /// features [1, FEATURES] → gates [1, 2·GATES] (forward | backward direction).
    pub project: Box<dyn Network>,
    /// fw_gates [1, SEQ_LEN, GATES] (oldest first) + bw_gates [1, GATES] of the newest frame → cmd [1, 2].
    pub recurrent: Box<dyn Network>,
    /// `recurrent` is the Rust recurrence, not the ONNX graph (telemetry, tests).
    pub native: bool,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PolicyOutput {
    pub v: f64,
    pub w: f64,
    pub source: Source,
}

/// A navigation policy: raw scan + goal in the robot frame → (v, ω).
///
/// Split in two so the loop can time preprocessing and inference separately without the
/// policy touching a clock.
pub trait Policy {
    fn name(&self) -> &'static str;
    /// Forget any history (called when the goal changes); ends a hand-over.
    fn reset(&mut self);
    /// Let the policy's fallback drive the next `ticks` ticks (a recovery after a stall: another
    /// network may find the way out of a place this one is stuck in). A policy without a
    /// fallback ignores it.
    fn hand_over(&mut self, _ticks: u32) {}
    /// Whether a network of this policy takes the robot's measured velocity (a CNN exported with
    /// the `velocity` input); the loop then feeds it with [`Policy::set_velocity`] every tick.
    fn uses_velocity(&self) -> bool {
        false
    }
    /// This tick's measured (v, ω) from odometry, finite, before [`Policy::prepare`]; ignored
    /// by a policy that does not use it.
    fn set_velocity(&mut self, _v: f64, _w: f64) {}
    /// Preprocess this tick's frame into the policy's own input buffers.
    fn prepare(&mut self, ranges: &[f32; BEAMS], goal_robot: [f64; 3]);
    /// Run the model(s) on the prepared frame.
    fn infer(&mut self) -> Result<PolicyOutput, InferenceError>;
    /// Run the model(s) once on the current buffers without changing any state, so their
    /// weights are in cache when the next frame arrives. `benches/idle_gap.rs` measures this
    /// remedy; it did not pay off on the dev VM, so the loop does not use it.
    fn warm(&mut self) -> Result<(), InferenceError> {
        Ok(())
    }
}

/// The thesis's CNN: one network, lidar [1, 360] + goal [1, 3] → cmd [1, 2]; with
/// [`CnnPolicy::with_velocity_input`] also the measured velocity [1, 2] (not in the thesis).
pub struct CnnPolicy {
    model: Box<dyn Network>,
    pre: Preprocessor,
    lidar: [f32; BEAMS],
    goal: [f32; 3],
    /// The normalised measured (v, ω), for a network with the `velocity` input.
    velocity: Option<[f32; 2]>,
}

impl CnnPolicy {
    pub fn new(model: Box<dyn Network>, pre: Preprocessor) -> Self {
        Self { model, pre, lidar: [0.0; BEAMS], goal: [0.0; 3], velocity: None }
    }

    /// The network takes a third input, the measured (v, ω), normalised as the command is.
    pub fn with_velocity_input(mut self) -> Self {
        let mut v = [0f32; 2];
        self.pre.velocity(0.0, 0.0, &mut v);
        self.velocity = Some(v);
        self
    }

    pub fn preprocessor(&self) -> &Preprocessor {
        &self.pre
    }

    /// The normalised network output for the prepared frame (tests compare it to PyTorch).
    pub fn infer_normalized(&mut self) -> Result<[f32; 2], InferenceError> {
        let mut out = [0f32; 2];
        match &self.velocity {
            Some(v) => self.model.run(&[&self.lidar, &self.goal, v], &mut out)?,
            None => self.model.run(&[&self.lidar, &self.goal], &mut out)?,
        }
        Ok(out)
    }
}

impl Policy for CnnPolicy {
    fn name(&self) -> &'static str {
        "cnn"
    }
    fn reset(&mut self) {}
    fn uses_velocity(&self) -> bool {
        self.velocity.is_some()
    }
    fn set_velocity(&mut self, v: f64, w: f64) {
        if let Some(buf) = self.velocity.as_mut() {
            self.pre.velocity(v, w, buf);
        }
    }
    fn prepare(&mut self, ranges: &[f32; BEAMS], goal_robot: [f64; 3]) {
        self.pre.lidar(ranges, &mut self.lidar);
        self.pre.goal(goal_robot, &mut self.goal);
    }
    fn infer(&mut self) -> Result<PolicyOutput, InferenceError> {
        let out = self.infer_normalized()?;
        let (v, w) = self.pre.denormalize(out);
        Ok(PolicyOutput { v, w, source: Source::Cnn })
    }
    fn warm(&mut self) -> Result<(), InferenceError> {
        self.infer_normalized().map(|_| ())
    }
}

/// The CNN-LSTM: the extractor (lidar [1, 360] + goal [1, 3] → features [1, 512]) runs once
/// per tick on the new frame only; the head (features [1, 8, 512] → cmd [1, 2]) runs the
/// bidirectional LSTM over the ordered window of the last 8 feature vectors. With a
/// [`SplitHead`], each frame's input projections are computed once, when it arrives, and the
/// tick runs only the recurrent part over the ring of projections.
pub struct CnnLstmPolicy {
    extractor: Box<dyn Network>,
    head: Box<dyn Network>,
    split: Option<SplitHead>,
    pre: Preprocessor,
    window: FeatureWindow<SEQ_LEN, FEATURES>,
    window_buf: Box<[f32; SEQ_LEN * FEATURES]>,
    features: [f32; FEATURES],
    /// Forward-direction gate pre-activations of the last `SEQ_LEN` frames (split head only).
    gates_window: Box<FeatureWindow<SEQ_LEN, GATES>>,
    gates_buf: Box<[f32; SEQ_LEN * GATES]>,
    /// The newest frame's projections: forward | backward.
    gates: Box<[f32; 2 * GATES]>,
    lidar: [f32; BEAMS],
    goal: [f32; 3],
    startup: StartupStrategy,
    fallback: Option<CnnPolicy>,
    raw: ([f32; BEAMS], [f64; 3]),
    /// Ticks the fallback still drives after a [`Policy::hand_over`].
    handover_ticks: u32,
    /// The fallback CNN's weight in the command once the head drives; 0 = the head alone.
    cnn_blend: f64,
}

impl CnnLstmPolicy {
    /// Who drives this tick instead of the head, if anyone: the fallback during a hand-over,
    /// or during start-up under [`StartupStrategy::CnnFallback`] (`fallback` is only kept then).
    fn fallback_source(&self) -> Option<Source> {
        if self.fallback.is_none() {
            None
        } else if self.handover_ticks > 0 {
            Some(Source::RecoveryCnn)
        } else if !self.window.is_full() && self.startup == StartupStrategy::CnnFallback {
            Some(Source::StartupCnn)
        } else {
            None
        }
    }

    /// `fallback` drives during start-up under [`StartupStrategy::CnnFallback`] (the loader
    /// requires it there); under `RepeatFirst` it is not used.
    pub fn new(extractor: Box<dyn Network>, head: Box<dyn Network>, pre: Preprocessor, startup: StartupStrategy, fallback: Option<CnnPolicy>) -> Self {
        Self {
            extractor,
            head,
            split: None,
            pre,
            window: FeatureWindow::new(),
            window_buf: Box::new([0.0; SEQ_LEN * FEATURES]),
            features: [0.0; FEATURES],
            gates_window: Box::new(FeatureWindow::new()),
            gates_buf: Box::new([0.0; SEQ_LEN * GATES]),
            gates: Box::new([0.0; 2 * GATES]),
            lidar: [0.0; BEAMS],
            goal: [0.0; 3],
            startup,
            fallback: if startup == StartupStrategy::CnnFallback { fallback } else { None },
            handover_ticks: 0,
            raw: ([0.0; BEAMS], [0.0; 3]),
            cnn_blend: 0.0,
        }
    }

    /// Once the head drives, command `(1 − weight)·head + weight·CNN` (each in m/s and rad/s,
    /// denormalised by its own model): two networks trained on the same labels err partly
    /// independently, so their mean errs less (an ensemble of two; `policy.cnn_blend`). The CNN
    /// is the start-up fallback, so this needs [`StartupStrategy::CnnFallback`]; without a
    /// fallback, or with weight 0, the head drives alone. `weight` is clamped to [0, 1] (the
    /// config validates it).
    pub fn with_cnn_blend(mut self, weight: f64) -> Self {
        self.cnn_blend = if weight.is_finite() { weight.clamp(0.0, 1.0) } else { 0.0 };
        self
    }

    /// The fallback CNN on this tick's raw frame (start-up, hand-over and blend all run it so);
    /// `None` without a fallback.
    fn run_fallback(&mut self) -> Result<Option<PolicyOutput>, InferenceError> {
        let Some(cnn) = self.fallback.as_mut() else { return Ok(None) };
        cnn.prepare(&self.raw.0, self.raw.1);
        cnn.infer().map(Some)
    }

    /// Whether the CNN runs beside the head once the window is full.
    fn blends(&self) -> bool {
        self.cnn_blend > 0.0 && self.fallback.is_some()
    }

    /// Run the head split (see [`HeadMode::Split`]); the window starts empty.
    pub fn with_split_head(mut self, split: SplitHead) -> Self {
        self.split = Some(split);
        self.reset();
        self
    }

    pub fn head_mode(&self) -> HeadMode {
        match &self.split {
            Some(s) if s.native => HeadMode::SplitNative,
            Some(_) => HeadMode::Split,
            None => HeadMode::Full,
        }
    }

    pub fn preprocessor(&self) -> &Preprocessor {
        &self.pre
    }

    pub fn window_len(&self) -> usize {
        self.window.len()
    }

    /// Extractor on the prepared frame → features (normalised space), pushed into the window;
    /// with a split head also the frame's projections, pushed into their ring.
    pub fn encode_frame(&mut self) -> Result<&[f32; FEATURES], InferenceError> {
        self.extractor.run(&[&self.lidar, &self.goal], &mut self.features)?;
        self.window.push(&self.features);
        if let Some(split) = &self.split {
            split.project.run(&[&self.features], &mut self.gates[..])?;
            let fw: &[f32; GATES] = self.gates[..GATES].try_into().expect("GATES floats");
            self.gates_window.push(fw);
        }
        Ok(&self.features)
    }

    /// Head on an explicit `SEQ_LEN × FEATURES` window (oldest first) → normalised (v, ω),
    /// always through the one-graph head.
    pub fn run_head(&self, window: &[f32], out: &mut [f32; 2]) -> Result<(), InferenceError> {
        self.head.run(&[window], out)
    }

    /// The split head on an explicit window (oldest first): each frame projected, then the
    /// recurrent part. For parity tests against [`Self::run_head`]; allocates.
    pub fn run_split_head(&self, window: &[f32], out: &mut [f32; 2]) -> Result<(), InferenceError> {
        let split = self.split.as_ref().ok_or_else(|| InferenceError { model: "head_recurrent", message: "this policy has no split head".into() })?;
        if window.len() != SEQ_LEN * FEATURES {
            return Err(InferenceError { model: "head_recurrent", message: format!("window has {} values, expected {}", window.len(), SEQ_LEN * FEATURES) });
        }
        let mut fw = vec![0f32; SEQ_LEN * GATES];
        let mut g = vec![0f32; 2 * GATES];
        for (k, frame) in window.chunks_exact(FEATURES).enumerate() {
            split.project.run(&[frame], &mut g)?;
            fw[k * GATES..(k + 1) * GATES].copy_from_slice(&g[..GATES]);
        }
        split.recurrent.run(&[&fw, &g[GATES..]], out)
    }

    /// The head on the current ring(s) → normalised (v, ω).
    fn head_on_window(&mut self, out: &mut [f32; 2]) -> Result<(), InferenceError> {
        match &self.split {
            Some(split) => {
                self.gates_window.write_ordered(&mut self.gates_buf[..]);
                split.recurrent.run(&[&self.gates_buf[..], &self.gates[GATES..]], out)
            }
            None => {
                self.window.write_ordered(&mut self.window_buf[..]);
                self.head.run(&[&self.window_buf[..]], out)
            }
        }
    }
}

impl Policy for CnnLstmPolicy {
    fn name(&self) -> &'static str {
        "cnn_lstm"
    }
    fn reset(&mut self) {
        self.window.reset();
        self.gates_window.reset();
        self.handover_ticks = 0;
    }
    fn hand_over(&mut self, ticks: u32) {
        if self.fallback.is_some() {
            self.handover_ticks = ticks;
        }
    }
    /// The head does not take the velocity; a fallback CNN with the input does.
    fn uses_velocity(&self) -> bool {
        self.fallback.as_ref().is_some_and(|c| c.uses_velocity())
    }
    fn set_velocity(&mut self, v: f64, w: f64) {
        if let Some(cnn) = self.fallback.as_mut() {
            cnn.set_velocity(v, w);
        }
    }
    fn prepare(&mut self, ranges: &[f32; BEAMS], goal_robot: [f64; 3]) {
        self.pre.lidar(ranges, &mut self.lidar);
        self.pre.goal(goal_robot, &mut self.goal);
        if self.fallback.is_some() {
            self.raw = (*ranges, goal_robot);
        }
    }
    fn infer(&mut self) -> Result<PolicyOutput, InferenceError> {
        self.encode_frame()?;
        // The fallback drives during a hand-over and during start-up; the window keeps filling
        // meanwhile, so the head takes (back) over on the last 8 frames.
        if let Some(source) = self.fallback_source() {
            if source == Source::RecoveryCnn {
                self.handover_ticks -= 1;
            }
            if let Some(o) = self.run_fallback()? {
                return Ok(PolicyOutput { source, ..o });
            }
        }
        let mut out = [0f32; 2];
        self.head_on_window(&mut out)?;
        let (v, w) = self.pre.denormalize(out);
        if self.blends() {
            if let Some(c) = self.run_fallback()? {
                let k = self.cnn_blend;
                return Ok(PolicyOutput { v: (1.0 - k) * v + k * c.v, w: (1.0 - k) * w + k * c.w, source: Source::Blend });
            }
        }
        Ok(PolicyOutput { v, w, source: Source::CnnLstm })
    }
    fn warm(&mut self) -> Result<(), InferenceError> {
        // The extractor (and projection) write into scratch copies, the head reads the last
        // ordered window: the rings and the output stay as they were.
        let mut scratch = self.features;
        self.extractor.run(&[&self.lidar, &self.goal], &mut scratch)?;
        let mut out = [0f32; 2];
        match &self.split {
            Some(split) => {
                let mut g = *self.gates;
                split.project.run(&[&scratch], &mut g[..])?;
                split.recurrent.run(&[&self.gates_buf[..], &self.gates[GATES..]], &mut out)?;
            }
            None => self.head.run(&[&self.window_buf[..]], &mut out)?,
        }
        if self.fallback_source().is_some() || self.blends() {
            if let Some(cnn) = self.fallback.as_mut() {
                cnn.warm()?;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::preprocess::{LidarSpec, Normalization};
    use std::cell::Cell;
    use std::rc::Rc;

    /// A stand-in network for the sequencing logic: writes `value` to every output and counts
    /// its runs; fails when asked to.
    struct Fixed {
        value: f32,
        runs: Rc<Cell<u32>>,
        fail: bool,
    }

    impl Network for Fixed {
        fn run(&self, _: &[&[f32]], out: &mut [f32]) -> Result<(), InferenceError> {
            self.runs.set(self.runs.get() + 1);
            if self.fail {
                return Err(InferenceError { model: "head", message: "engine error".into() });
            }
            out.fill(self.value);
            Ok(())
        }
    }

    fn pre() -> Preprocessor {
        let l = LidarSpec { beams: BEAMS, angle_min: 0.0, angle_increment: 0.0174533, range_min: 0.12, range_max: 3.5, no_return_sentinel: -1.0 };
        let n = Normalization { lidar_mean: 0.0, lidar_std: 1.0, goal_mean: [0.0; 3], goal_std: [1.0; 3], cmd_mean: [0.0; 2], cmd_std: [1.0; 2] };
        Preprocessor::new(&l, &n)
    }

    fn net(value: f32, fail: bool) -> (Box<dyn Network>, Rc<Cell<u32>>) {
        let runs = Rc::new(Cell::new(0));
        (Box::new(Fixed { value, runs: runs.clone(), fail }), runs)
    }

    #[test]
    fn cnn_fallback_drives_until_the_window_is_full_then_the_head() {
        let (ext, ext_runs) = net(0.0, false);
        let (head, head_runs) = net(0.5, false);
        let (cnn, cnn_runs) = net(0.1, false);
        let mut p = CnnLstmPolicy::new(ext, head, pre(), StartupStrategy::CnnFallback, Some(CnnPolicy::new(cnn, pre())));
        let ranges = [1.0f32; BEAMS];
        for tick in 1..=SEQ_LEN + 2 {
            p.prepare(&ranges, [1.0, 0.0, 0.0]);
            let o = p.infer().unwrap();
            if tick < SEQ_LEN {
                assert_eq!((o.source, o.v as f32), (Source::StartupCnn, 0.1), "tick {tick}");
            } else {
                assert_eq!((o.source, o.v as f32), (Source::CnnLstm, 0.5), "tick {tick}");
            }
        }
        // The extractor runs on every frame (the window fills during start-up), the head only
        // once the window is full, the CNN only before.
        assert_eq!((ext_runs.get(), head_runs.get(), cnn_runs.get()), (SEQ_LEN as u32 + 2, 3, SEQ_LEN as u32 - 1));
        // A new goal empties the window: the fallback drives again.
        p.reset();
        p.prepare(&ranges, [1.0, 0.0, 0.0]);
        assert_eq!(p.infer().unwrap().source, Source::StartupCnn);
    }

    #[test]
    fn a_hand_over_lets_the_fallback_drive_its_ticks_while_the_window_keeps_filling() {
        let (ext, ext_runs) = net(0.0, false);
        let (head, _) = net(0.5, false);
        let (cnn, cnn_runs) = net(0.1, false);
        let mut p = CnnLstmPolicy::new(ext, head, pre(), StartupStrategy::CnnFallback, Some(CnnPolicy::new(cnn, pre())));
        let ranges = [1.0f32; BEAMS];
        let step = |p: &mut CnnLstmPolicy| {
            p.prepare(&ranges, [1.0, 0.0, 0.0]);
            p.infer().unwrap().source
        };
        for _ in 0..SEQ_LEN {
            step(&mut p);
        }
        assert_eq!(step(&mut p), Source::CnnLstm);
        // A stall resets the window, then hands over for 12 ticks: the CNN drives all 12 (past
        // the 8 of start-up), the head takes back over on a full window at once.
        p.reset();
        p.hand_over(12);
        let cnn_before = cnn_runs.get();
        let sources: Vec<Source> = (0..13).map(|_| step(&mut p)).collect();
        assert_eq!(&sources[..12], &[Source::RecoveryCnn; 12]);
        assert_eq!(sources[12], Source::CnnLstm);
        assert_eq!(cnn_runs.get() - cnn_before, 12);
        assert_eq!(ext_runs.get(), SEQ_LEN as u32 + 1 + 13, "the extractor ran on every frame");
        // A new goal ends a hand-over.
        p.hand_over(5);
        p.reset();
        assert_eq!(step(&mut p), Source::StartupCnn);
        // Without a fallback (the thesis's padding) there is nothing to hand over to.
        let (ext, _) = net(0.0, false);
        let (head, _) = net(0.5, false);
        let mut q = CnnLstmPolicy::new(ext, head, pre(), StartupStrategy::RepeatFirst, None);
        q.hand_over(5);
        q.prepare(&ranges, [1.0, 0.0, 0.0]);
        assert_eq!(q.infer().unwrap().source, Source::CnnLstm);
    }

    #[test]
    fn a_cnn_blend_mixes_the_two_commands_once_the_head_drives() {
        let (ext, _) = net(0.0, false);
        let (head, head_runs) = net(0.5, false);
        let (cnn, cnn_runs) = net(0.1, false);
        let mut p = CnnLstmPolicy::new(ext, head, pre(), StartupStrategy::CnnFallback, Some(CnnPolicy::new(cnn, pre()))).with_cnn_blend(0.25);
        let ranges = [1.0f32; BEAMS];
        let outs: Vec<PolicyOutput> = (0..SEQ_LEN + 1)
            .map(|_| {
                p.prepare(&ranges, [1.0, 0.0, 0.0]);
                p.infer().unwrap()
            })
            .collect();
        // Start-up: the CNN alone, as without a blend.
        assert!(outs[..SEQ_LEN - 1].iter().all(|o| o.source == Source::StartupCnn && o.v as f32 == 0.1));
        // Then 0.75 · head + 0.25 · CNN, in both outputs, both networks run each tick.
        for o in &outs[SEQ_LEN - 1..] {
            assert_eq!(o.source, Source::Blend);
            assert!((o.v - (0.75 * 0.5 + 0.25 * 0.1)).abs() < 1e-6 && (o.w - o.v).abs() < 1e-12, "{o:?}");
        }
        assert_eq!((head_runs.get(), cnn_runs.get()), (2, SEQ_LEN as u32 + 1));
        // A hand-over still gives the CNN the wheel alone.
        p.hand_over(1);
        p.prepare(&ranges, [1.0, 0.0, 0.0]);
        assert_eq!(p.infer().unwrap().source, Source::RecoveryCnn);
        // Weight 0, or no fallback to blend with (the thesis's padding): the head alone.
        for (startup, weight) in [(StartupStrategy::CnnFallback, 0.0), (StartupStrategy::RepeatFirst, 0.5)] {
            let (ext, _) = net(0.0, false);
            let (head, _) = net(0.5, false);
            let (cnn, _) = net(0.1, false);
            let mut q = CnnLstmPolicy::new(ext, head, pre(), startup, Some(CnnPolicy::new(cnn, pre()))).with_cnn_blend(weight);
            let mut last = None;
            for _ in 0..SEQ_LEN {
                q.prepare(&ranges, [1.0, 0.0, 0.0]);
                last = Some(q.infer().unwrap());
            }
            let o = last.unwrap();
            assert_eq!((o.source, o.v as f32), (Source::CnnLstm, 0.5), "{startup:?} {weight}");
        }
        // A CNN that fails fails the tick (no silent head-only command).
        let (ext, _) = net(0.0, false);
        let (head, _) = net(0.5, false);
        let (cnn, _) = net(0.1, true);
        let mut q = CnnLstmPolicy::new(ext, head, pre(), StartupStrategy::CnnFallback, Some(CnnPolicy::new(cnn, pre()))).with_cnn_blend(0.5);
        q.prepare(&ranges, [1.0, 0.0, 0.0]);
        assert!(q.infer().is_err());
    }

    /// A network computed by a closure over its inputs (counts its runs).
    struct FnNet<F: Fn(&[&[f32]], &mut [f32])>(F, Rc<Cell<u32>>);

    impl<F: Fn(&[&[f32]], &mut [f32])> Network for FnNet<F> {
        fn run(&self, inputs: &[&[f32]], out: &mut [f32]) -> Result<(), InferenceError> {
            self.1.set(self.1.get() + 1);
            (self.0)(inputs, out);
            Ok(())
        }
    }

    #[test]
    fn split_head_projects_each_frame_once_and_sees_the_window_oldest_first() {
        // Extractor: features = the frame's goal x (1, 2, 3, …). Projection: forward gates =
        // features[0], backward gates = −features[0]. Recurrent: cmd = (Σ over the window of
        // position-weighted forward gates, the backward gates' value) — order-sensitive.
        let ex_runs = Rc::new(Cell::new(0));
        let proj_runs = Rc::new(Cell::new(0));
        let rec_runs = Rc::new(Cell::new(0));
        let ext = FnNet(|i: &[&[f32]], o: &mut [f32]| o.fill(i[1][0]), ex_runs.clone());
        let project = FnNet(
            |i: &[&[f32]], o: &mut [f32]| {
                o[..GATES].fill(i[0][0]);
                o[GATES..].fill(-i[0][0]);
            },
            proj_runs.clone(),
        );
        let recurrent = FnNet(
            |i: &[&[f32]], o: &mut [f32]| {
                assert_eq!((i[0].len(), i[1].len()), (SEQ_LEN * GATES, GATES));
                o[0] = i[0].chunks_exact(GATES).enumerate().map(|(k, g)| (k + 1) as f32 * g[GATES - 1]).sum();
                o[1] = i[1][0];
            },
            rec_runs.clone(),
        );
        let (head, head_runs) = net(9.0, false);
        let split = SplitHead { project: Box::new(project), recurrent: Box::new(recurrent), native: false };
        let mut p = CnnLstmPolicy::new(Box::new(ext), head, pre(), StartupStrategy::RepeatFirst, None).with_split_head(split);
        assert_eq!(p.head_mode(), HeadMode::Split);
        let ranges = [1.0f32; BEAMS];
        let weighted = |frames: &[f32]| -> f32 { frames.iter().enumerate().map(|(k, f)| (k + 1) as f32 * f).sum() };
        for tick in 1..=SEQ_LEN + 3 {
            p.prepare(&ranges, [tick as f64, 0.0, 0.0]);
            let o = p.infer().unwrap();
            // The window oldest first, padded at the front with the oldest frame.
            let first = tick.saturating_sub(SEQ_LEN) + 1;
            let mut frames: Vec<f32> = (first..=tick).map(|t| t as f32).collect();
            while frames.len() < SEQ_LEN {
                frames.insert(0, first as f32);
            }
            assert_eq!((o.v as f32, o.w as f32), (weighted(&frames), -(tick as f32)), "tick {tick}");
        }
        let n = SEQ_LEN as u32 + 3;
        assert_eq!((ex_runs.get(), proj_runs.get(), rec_runs.get(), head_runs.get()), (n, n, n, 0));
        // A reset empties the projection ring too: the next window is the new frame repeated.
        p.reset();
        p.prepare(&ranges, [50.0, 0.0, 0.0]);
        assert_eq!(p.infer().unwrap().v as f32, weighted(&[50.0; SEQ_LEN]));
    }

    #[test]
    fn a_cnn_with_the_velocity_input_gets_the_normalised_measured_velocity() {
        // cmd statistics (mean 0.1, 0.0; std 0.05, 2.0): the velocity is normalised with them.
        let l = LidarSpec { beams: BEAMS, angle_min: 0.0, angle_increment: 0.0174533, range_min: 0.12, range_max: 3.5, no_return_sentinel: -1.0 };
        let n = Normalization { lidar_mean: 0.0, lidar_std: 1.0, goal_mean: [0.0; 3], goal_std: [1.0; 3], cmd_mean: [0.1, 0.0], cmd_std: [0.05, 2.0] };
        let pre = Preprocessor::new(&l, &n);
        // cmd_norm = the third input as it arrives (identity denormalised back below)
        let echo = |i: &[&[f32]], o: &mut [f32]| {
            assert_eq!(i.len(), 3, "lidar, goal, velocity");
            o.copy_from_slice(i[2]);
        };
        let runs = Rc::new(Cell::new(0));
        let mut p = CnnPolicy::new(Box::new(FnNet(echo, runs.clone())), pre).with_velocity_input();
        assert!(p.uses_velocity());
        let ranges = [1.0f32; BEAMS];
        p.prepare(&ranges, [1.0, 0.0, 0.0]);
        // before any measurement: at rest
        assert_eq!(p.infer_normalized().unwrap(), [(0.0 - 0.1) / 0.05, 0.0]);
        p.set_velocity(0.2, -1.0);
        p.prepare(&ranges, [1.0, 0.0, 0.0]);
        assert_eq!(p.infer_normalized().unwrap(), [(0.2f32 - 0.1) / 0.05, -1.0 / 2.0]);
        let o = p.infer().unwrap();
        assert!((o.v - 0.2).abs() < 1e-6 && (o.w + 1.0).abs() < 1e-6, "{o:?}");
        // the CNN-LSTM passes it to its fallback CNN, which drives start-up
        let (ext, _) = net(0.0, false);
        let (head, _) = net(0.0, false);
        let mut q = CnnLstmPolicy::new(ext, head, pre, StartupStrategy::CnnFallback, Some(p));
        assert!(q.uses_velocity());
        q.set_velocity(0.1, 2.0);
        q.prepare(&ranges, [1.0, 0.0, 0.0]);
        let o = q.infer().unwrap();
        assert_eq!(o.source, Source::StartupCnn);
        assert!((o.v - 0.1).abs() < 1e-6 && (o.w - 2.0).abs() < 1e-6, "{o:?}");
        // a plain CNN neither uses it nor passes a third input
        let plain = CnnPolicy::new(Box::new(FnNet(|i: &[&[f32]], o: &mut [f32]| o.fill(i.len() as f32), Rc::new(Cell::new(0)))), pre);
        assert!(!plain.uses_velocity());
        let mut plain = plain;
        plain.set_velocity(0.2, 1.0);
        assert_eq!(plain.infer_normalized().unwrap(), [2.0, 2.0]);
        assert_eq!(runs.get(), 4);
    }

    #[test]
    fn repeat_first_uses_the_head_from_the_first_frame_and_errors_propagate() {
        let (ext, _) = net(0.0, false);
        let (head, _) = net(0.0, true);
        let mut p = CnnLstmPolicy::new(ext, head, pre(), StartupStrategy::RepeatFirst, None);
        p.prepare(&[1.0; BEAMS], [1.0, 0.0, 0.0]);
        let e = p.infer().unwrap_err();
        assert_eq!(e.model, "head");
        assert_eq!("repeat_first".parse::<StartupStrategy>(), Ok(StartupStrategy::RepeatFirst));
        assert!("thesis".parse::<StartupStrategy>().unwrap_err().contains("cnn_fallback"));
        assert_eq!("split".parse::<HeadMode>(), Ok(HeadMode::Split));
        assert!("half".parse::<HeadMode>().unwrap_err().contains("full, split"));
    }
}

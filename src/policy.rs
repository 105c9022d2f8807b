//! Navigation policies behind one trait: the CNN and the CNN-LSTM (feature extractor once per
//! tick on the new frame, a ring of the last 8 feature vectors, the BiLSTM head on the window).

use std::path::Path;

use crate::model::{ModelError, ModelKind, ModelMeta, OnnxModel};
use crate::preprocess::Preprocessor;
use crate::window::FeatureWindow;
use crate::wire::BEAMS;

/// Frames in the CNN-LSTM window.
pub const SEQ_LEN: usize = 8;
/// Features per frame.
pub const FEATURES: usize = 512;

/// Which model produced a command (telemetry).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Source {
    Cnn,
    CnnLstm,
    /// The CNN-LSTM's start-up fallback to the CNN (window not yet full).
    StartupCnn,
}

/// What CNN-LSTM does before the window holds `SEQ_LEN` real frames.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Deserialize, serde::Serialize, clap::ValueEnum)]
#[value(rename_all = "snake_case")]
#[serde(rename_all = "snake_case")]
pub enum StartupStrategy {
    /// Drive with the CNN until 8 real frames exist (needs the CNN model too).
    CnnFallback,
    /// Pad the window with copies of the oldest frame (the thesis's behaviour, situation A2).
    RepeatFirst,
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
    /// Forget any history (called when the goal changes).
    fn reset(&mut self);
    /// Preprocess this tick's frame into the policy's own input buffers.
    fn prepare(&mut self, ranges: &[f32; BEAMS], goal_robot: [f64; 3]);
    /// Run the model(s) on the prepared frame.
    fn infer(&mut self) -> Result<PolicyOutput, ModelError>;
    /// Run the model(s) once on the current buffers without changing any state, so their
    /// weights are in cache when the next frame arrives. `benches/idle_gap.rs` measures this
    /// remedy; it did not pay off on the dev VM, so the loop does not use it.
    fn warm(&mut self) -> Result<(), ModelError> {
        Ok(())
    }
}

/// The thesis's CNN: one ONNX model, lidar + goal → (v, ω).
pub struct CnnPolicy {
    pub meta: ModelMeta,
    model: OnnxModel,
    pre: Preprocessor,
    lidar: [f32; BEAMS],
    goal: [f32; 3],
}

impl CnnPolicy {
    pub fn load(meta_path: &Path) -> Result<Self, ModelError> {
        let meta = ModelMeta::load(meta_path)?;
        if meta.kind != ModelKind::Cnn {
            return Err(ModelError::Meta { path: meta.path.clone(), message: format!("field `kind`: expected \"cnn\", found {:?}", meta.kind) });
        }
        let model = OnnxModel::load(&meta, "model", &[("lidar", &[1, BEAMS]), ("goal", &[1, 3])], ("cmd", &[1, 2]))?;
        let pre = Preprocessor::new(&meta.lidar, &meta.normalization);
        Ok(Self { meta, model, pre, lidar: [0.0; BEAMS], goal: [0.0; 3] })
    }

    pub fn preprocessor(&self) -> &Preprocessor {
        &self.pre
    }

    /// The normalised network output for the prepared frame (tests compare it to PyTorch).
    pub fn infer_normalized(&mut self) -> Result<[f32; 2], ModelError> {
        let mut out = [0f32; 2];
        self.model.run(&[&self.lidar, &self.goal], &mut out)?;
        Ok(out)
    }
}

impl Policy for CnnPolicy {
    fn name(&self) -> &'static str {
        "cnn"
    }
    fn reset(&mut self) {}
    fn prepare(&mut self, ranges: &[f32; BEAMS], goal_robot: [f64; 3]) {
        self.pre.lidar(ranges, &mut self.lidar);
        self.pre.goal(goal_robot, &mut self.goal);
    }
    fn infer(&mut self) -> Result<PolicyOutput, ModelError> {
        let out = self.infer_normalized()?;
        let (v, w) = self.pre.denormalize(out);
        Ok(PolicyOutput { v, w, source: Source::Cnn })
    }
    fn warm(&mut self) -> Result<(), ModelError> {
        self.infer_normalized().map(|_| ())
    }
}

/// The CNN-LSTM: the extractor runs once per tick on the new frame only; the head runs the
/// bidirectional LSTM over the ordered window of the last 8 feature vectors.
pub struct CnnLstmPolicy {
    pub meta: ModelMeta,
    extractor: OnnxModel,
    head: OnnxModel,
    pre: Preprocessor,
    window: FeatureWindow<SEQ_LEN, FEATURES>,
    window_buf: Box<[f32; SEQ_LEN * FEATURES]>,
    features: [f32; FEATURES],
    lidar: [f32; BEAMS],
    goal: [f32; 3],
    startup: StartupStrategy,
    fallback: Option<CnnPolicy>,
    raw: ([f32; BEAMS], [f64; 3]),
}

impl CnnLstmPolicy {
    /// Load the CNN-LSTM; `cnn_meta` is required for [`StartupStrategy::CnnFallback`].
    pub fn load(meta_path: &Path, startup: StartupStrategy, cnn_meta: Option<&Path>) -> Result<Self, ModelError> {
        let meta = ModelMeta::load(meta_path)?;
        if meta.kind != ModelKind::CnnLstm {
            return Err(ModelError::Meta { path: meta.path.clone(), message: format!("field `kind`: expected \"cnn_lstm\", found {:?}", meta.kind) });
        }
        if meta.sequence_length != Some(SEQ_LEN) || meta.feature_size != Some(FEATURES) {
            return Err(ModelError::Meta {
                path: meta.path.clone(),
                message: format!("fields `sequence_length`/`feature_size`: this runtime is built for {SEQ_LEN} × {FEATURES}, found {:?} × {:?}", meta.sequence_length, meta.feature_size),
            });
        }
        let extractor = OnnxModel::load(&meta, "extractor", &[("lidar", &[1, BEAMS]), ("goal", &[1, 3])], ("features", &[1, FEATURES]))?;
        let head = OnnxModel::load(&meta, "head", &[("features", &[1, SEQ_LEN, FEATURES])], ("cmd", &[1, 2]))?;
        let fallback = match (startup, cnn_meta) {
            (StartupStrategy::CnnFallback, Some(p)) => Some(CnnPolicy::load(p)?),
            (StartupStrategy::CnnFallback, None) => {
                return Err(ModelError::Meta { path: meta.path.clone(), message: "start-up strategy `cnn_fallback` needs the CNN model (policy.cnn_model)".into() })
            }
            (StartupStrategy::RepeatFirst, _) => None,
        };
        let pre = Preprocessor::new(&meta.lidar, &meta.normalization);
        Ok(Self {
            meta,
            extractor,
            head,
            pre,
            window: FeatureWindow::new(),
            window_buf: Box::new([0.0; SEQ_LEN * FEATURES]),
            features: [0.0; FEATURES],
            lidar: [0.0; BEAMS],
            goal: [0.0; 3],
            startup,
            fallback,
            raw: ([0.0; BEAMS], [0.0; 3]),
        })
    }

    pub fn preprocessor(&self) -> &Preprocessor {
        &self.pre
    }

    pub fn window_len(&self) -> usize {
        self.window.len()
    }

    /// Extractor on the prepared frame → features (normalised space), pushed into the window.
    pub fn encode_frame(&mut self) -> Result<&[f32; FEATURES], ModelError> {
        self.extractor.run(&[&self.lidar, &self.goal], &mut self.features)?;
        self.window.push(&self.features);
        Ok(&self.features)
    }

    /// Head on an explicit `SEQ_LEN × FEATURES` window (oldest first) → normalised (v, ω).
    pub fn run_head(&self, window: &[f32], out: &mut [f32; 2]) -> Result<(), ModelError> {
        self.head.run(&[window], out)
    }
}

impl Policy for CnnLstmPolicy {
    fn name(&self) -> &'static str {
        "cnn_lstm"
    }
    fn reset(&mut self) {
        self.window.reset();
    }
    fn prepare(&mut self, ranges: &[f32; BEAMS], goal_robot: [f64; 3]) {
        self.pre.lidar(ranges, &mut self.lidar);
        self.pre.goal(goal_robot, &mut self.goal);
        if self.fallback.is_some() {
            self.raw = (*ranges, goal_robot);
        }
    }
    fn infer(&mut self) -> Result<PolicyOutput, ModelError> {
        self.encode_frame()?;
        if !self.window.is_full() {
            if let (StartupStrategy::CnnFallback, Some(cnn)) = (self.startup, self.fallback.as_mut()) {
                cnn.prepare(&self.raw.0, self.raw.1);
                let o = cnn.infer()?;
                return Ok(PolicyOutput { source: Source::StartupCnn, ..o });
            }
        }
        self.window.write_ordered(&mut self.window_buf[..]);
        let mut out = [0f32; 2];
        self.head.run(&[&self.window_buf[..]], &mut out)?;
        let (v, w) = self.pre.denormalize(out);
        Ok(PolicyOutput { v, w, source: Source::CnnLstm })
    }
    fn warm(&mut self) -> Result<(), ModelError> {
        // The extractor writes into a scratch copy, the head reads the last ordered window:
        // the ring and the output stay as they were.
        let mut scratch = self.features;
        self.extractor.run(&[&self.lidar, &self.goal], &mut scratch)?;
        let mut out = [0f32; 2];
        self.head.run(&[&self.window_buf[..]], &mut out)?;
        if !self.window.is_full() {
            if let Some(cnn) = self.fallback.as_mut() {
                cnn.warm()?;
            }
        }
        Ok(())
    }
}

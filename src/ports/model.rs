//! Loading shipped models: the metadata JSON beside each ONNX file (normalisation, shapes,
//! sequence length, limits), checked against the ONNX graph, then a tract plan built once.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use serde::Deserialize;
use sha2::{Digest, Sha256};
use tract_onnx::prelude::*;
use tract_onnx::tract_core::tract_data::knobs::KnobScope;

use e2enav_msgs::wire::BEAMS;

use crate::core::control::ScanGeometry;
use crate::core::policy::{CnnLstmPolicy, CnnPolicy, HeadMode, InferenceError, Network, Policy, SplitHead, StartupStrategy, FEATURES, GATES, SEQ_LEN};
use crate::core::preprocess::Preprocessor;
use crate::ports::config::{Config, PolicyKind};

/// Errors from loading a model or its metadata. Each names the file and what was expected.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    #[error("cannot read model metadata {path}: {source}")]
    ReadMeta { path: PathBuf, source: std::io::Error },
    #[error("model metadata {path} is not valid: {message}")]
    Meta { path: PathBuf, message: String },
    #[error("cannot read ONNX file {path}: {source}")]
    ReadOnnx { path: PathBuf, source: std::io::Error },
    #[error("ONNX file {path} does not match its metadata: sha256 is {actual}, metadata {meta} says {expected}")]
    Checksum { path: PathBuf, meta: PathBuf, expected: String, actual: String },
    #[error("ONNX file {path} cannot be loaded: {message}")]
    Onnx { path: PathBuf, message: String },
    #[error("ONNX file {path}: {what} expected {expected}, found {found}")]
    Signature { path: PathBuf, what: String, expected: String, found: String },
    #[error(transparent)]
    Inference(#[from] InferenceError),
    #[error("ONNX file {path} cannot be run by the {backend} backend: {message}")]
    Backend { path: PathBuf, backend: &'static str, message: String },
    #[error("model metadata {path}: its {precision} variant cannot be run by the {backend} backend: {message}")]
    VariantBackend { path: PathBuf, precision: &'static str, backend: &'static str, message: String },
    #[error("model metadata {path}: its {precision} variant is not validated on this CPU: {message}")]
    VariantCpu { path: PathBuf, precision: &'static str, message: String },
    #[error("model metadata {path} says \"trained\": false (random weights); refusing to drive with it (pass --allow-untrained for tests)")]
    Untrained { path: PathBuf },
}

/// Whether this CPU has the int8 dot-product instructions the int8 variants were validated with
/// (x86: VNNI). Without them onnxruntime's u8 x s8 matmuls go through 16-bit intermediate sums
/// that saturate (measured: CNN-LSTM |Δω| 0.17 rad/s vs 0.011 with VNNI, same files and frames).
/// Other architectures are not validated either.
pub fn cpu_has_int8_dot_product() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx512vnni") || std::arch::is_x86_feature_detected!("avxvnni")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Which engine runs the ONNX graphs (`policy.backend`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Backend {
    /// tract, pure Rust, linked in (the default).
    Tract,
    /// onnxruntime, loaded at run time from its shared library (cargo feature `onnxruntime`).
    Onnxruntime,
}

crate::core::named_enum!(Backend { Tract => "tract", Onnxruntime => "onnxruntime" });

/// Which weights run (`policy.precision`): the f32 export, its matrix-vector weights stored as
/// f16 (tract), or its int8 variant (`variants.int8` in the same metadata file, made by
/// `python -m e2enav_train.quantize`; onnxruntime).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Precision {
    /// The trained f32 graphs (`onnx`).
    #[default]
    F32,
    /// The int8 graphs of `variants.int8` (fewer weight bytes; onnxruntime only).
    Int8,
    /// The f32 graphs with the weights of their large matrix-vector products (the dense layers
    /// after the convolutions, the head's per-frame projection) stored as f16 when the plan is
    /// built ([`store_weights_f16`]; tract only, no files of its own): half the bytes of the
    /// memory-bound products, f32 arithmetic.
    F16,
}

crate::core::named_enum!(Precision { F32 => "f32", Int8 => "int8", F16 => "f16" });

/// The weight bytes the f16 plan of `path` (an ONNX file, inputs fixed to `inputs`) stores as
/// f16, counted as f32: for the benches' bytes-per-tick columns.
pub fn f16_stored_bytes(path: &Path, inputs: &[&[usize]]) -> TractResult<usize> {
    let mut model = tract_onnx::onnx().model_for_path(path)?;
    for (i, shape) in inputs.iter().enumerate() {
        model = model.with_input_fact(i, f32::fact(*shape).into())?;
    }
    let mut typed = model.into_typed()?.into_decluttered()?;
    Ok(store_weights_f16(&mut typed, F16_MIN_WEIGHT_BYTES)?.iter().map(|(_, b)| b).sum())
}

/// The smallest weight (bytes, f32) that [`Precision::F16`] stores as f16: the dense layers of
/// 0.25–11 MiB; smaller ones (the first goal layers, the 2-output layer) stay f32 (cache-resident).
pub const F16_MIN_WEIGHT_BYTES: usize = 256 << 10;

/// How a model's graphs run: the engine and the weights' precision.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Engine {
    pub backend: Backend,
    pub precision: Precision,
}

impl Engine {
    /// The f32 graphs on `backend`.
    pub fn f32(backend: Backend) -> Self {
        Self { backend, precision: Precision::F32 }
    }
}

#[derive(Debug, Clone, Deserialize)]
pub struct TensorSpec {
    pub name: String,
    pub shape: Vec<usize>,
}

#[derive(Debug, Clone, Deserialize)]
pub struct OnnxSpec {
    pub file: String,
    pub sha256: String,
    pub inputs: Vec<TensorSpec>,
    pub outputs: Vec<TensorSpec>,
}

pub use crate::core::preprocess::{LidarSpec, Normalization};

/// A reduced-precision variant of the graphs (`variants.<name>` in the metadata): the same roles
/// and signatures as `onnx`, and the backends that can run them (its other fields, how it was made
/// and its measured distance from f32, are for people).
#[derive(Debug, Clone, Deserialize)]
pub struct VariantSpec {
    pub onnx: std::collections::BTreeMap<String, OnnxSpec>,
    pub backends: Vec<Backend>,
}

#[derive(Debug, Clone, Copy, Deserialize)]
pub struct RobotLimits {
    pub v_max: f64,
    pub w_max: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ModelKind {
    Cnn,
    CnnLstm,
}

/// Parsed, validated `<model>.json`.
#[derive(Debug, Clone, Deserialize)]
pub struct ModelMeta {
    pub format: String,
    pub kind: ModelKind,
    pub trained: bool,
    pub onnx: std::collections::BTreeMap<String, OnnxSpec>,
    pub lidar: LidarSpec,
    pub normalization: Normalization,
    pub sequence_length: Option<usize>,
    pub feature_size: Option<usize>,
    pub robot_limits: RobotLimits,
    pub training: Option<serde_json::Value>,
    #[serde(default)]
    pub variants: std::collections::BTreeMap<String, VariantSpec>,
    /// The graphs `onnx` holds now: f32, or the int8 variant after [`ModelMeta::load_as`].
    #[serde(skip)]
    pub precision: Precision,
    #[serde(skip)]
    pub path: PathBuf,
}

pub const META_FORMAT: &str = "e2enav-model/1";

impl ModelMeta {
    /// Read and validate a metadata file.
    pub fn load(path: &Path) -> Result<Self, ModelError> {
        let text = std::fs::read_to_string(path).map_err(|source| ModelError::ReadMeta { path: path.to_path_buf(), source })?;
        let mut m: ModelMeta = serde_json::from_str(&text).map_err(|e| ModelError::Meta { path: path.to_path_buf(), message: e.to_string() })?;
        m.path = path.to_path_buf();
        m.validate()?;
        Ok(m)
    }

    /// Read and validate a metadata file, with `onnx` holding the graphs `engine` runs: the
    /// f32 ones, or those of `variants.int8`, refused if that variant is missing or its graphs
    /// are not made for `engine.backend`.
    pub fn load_as(path: &Path, engine: Engine) -> Result<Self, ModelError> {
        let mut m = Self::load(path)?;
        if engine.precision == Precision::F32 {
            return Ok(m);
        }
        if engine.precision == Precision::F16 {
            // Made from the f32 graphs when the plan is built: nothing to look up.
            if engine.backend != Backend::Tract {
                return Err(ModelError::VariantBackend {
                    path: m.path.clone(),
                    precision: "f16",
                    backend: engine.backend.name(),
                    message: "f16 weight storage is made by tract's plan builder: set policy.backend = \"tract\", or policy.precision = \"f32\"".into(),
                });
            }
            m.precision = Precision::F16;
            return Ok(m);
        }
        let name = engine.precision.name();
        let Some(v) = m.variants.remove(name) else {
            return Err(m.bad(format!("field `variants.{name}`: missing, and policy.precision = {name:?} needs it (make it with `python -m e2enav_train.quantize {} --data <dataset root>`, or set policy.precision = \"f32\")", m.path.display())));
        };
        if !v.backends.contains(&engine.backend) {
            let names: Vec<&str> = v.backends.iter().map(|b| b.name()).collect();
            return Err(ModelError::VariantBackend {
                path: m.path.clone(),
                precision: name,
                backend: engine.backend.name(),
                message: format!("its graphs run on {names:?} only (`variants.{name}.backends`; the int8 LSTM is onnxruntime's DynamicQuantizeLSTM): set policy.backend = \"onnxruntime\", or policy.precision = \"f32\""),
            });
        }
        for r in m.required_roles() {
            if !v.onnx.contains_key(*r) {
                return Err(m.bad(format!("field `variants.{name}.onnx.{r}`: missing (the {name} variant must hold every graph of a {:?} model)", m.kind)));
            }
        }
        m.onnx = v.onnx;
        m.precision = engine.precision;
        Ok(m)
    }

    /// The int8 graphs are refused on a CPU without VNNI, after every check of the files (so a
    /// bad file is named as such on every CPU): see [`cpu_has_int8_dot_product`].
    fn refuse_int8_without_vnni(&self) -> Result<(), ModelError> {
        if self.precision != Precision::Int8 || cpu_has_int8_dot_product() {
            return Ok(());
        }
        Err(ModelError::VariantCpu {
            path: self.path.clone(),
            precision: self.precision.name(),
            message: "it was validated on x86 CPUs with VNNI (avx512_vnni or avx_vnni), which this one lacks; without it onnxruntime's u8 x s8 kernels saturate in 16 bits and the CNN-LSTM's int8 commands were measured 0.17 rad/s off f32 (bound 0.06): set policy.precision = \"f32\"".into(),
        })
    }

    fn required_roles(&self) -> &'static [&'static str] {
        match self.kind {
            ModelKind::Cnn => &["model"],
            ModelKind::CnnLstm => &["extractor", "head"],
        }
    }

    fn bad(&self, message: String) -> ModelError {
        ModelError::Meta { path: self.path.clone(), message }
    }

    fn validate(&self) -> Result<(), ModelError> {
        if self.format != META_FORMAT {
            return Err(self.bad(format!("field `format`: expected {META_FORMAT:?}, found {:?}", self.format)));
        }
        let l = &self.lidar;
        if l.beams != BEAMS {
            return Err(self.bad(format!("field `lidar.beams`: expected {BEAMS}, found {}", l.beams)));
        }
        if !(l.range_min > 0.0 && l.range_max > l.range_min && l.range_max.is_finite()) {
            return Err(self.bad(format!("fields `lidar.range_min/range_max`: expected 0 < min < max, found {} / {}", l.range_min, l.range_max)));
        }
        if !(l.angle_increment > 0.0 && l.angle_min.is_finite()) {
            return Err(self.bad(format!("field `lidar.angle_increment`: expected > 0, found {}", l.angle_increment)));
        }
        let n = &self.normalization;
        let stds = [n.lidar_std, n.goal_std[0], n.goal_std[1], n.goal_std[2], n.cmd_std[0], n.cmd_std[1]];
        let means = [n.lidar_mean, n.goal_mean[0], n.goal_mean[1], n.goal_mean[2], n.cmd_mean[0], n.cmd_mean[1]];
        if stds.iter().any(|s| !(s.is_finite() && *s > 1e-9)) || means.iter().any(|m| !m.is_finite()) {
            return Err(self.bad(format!("field `normalization`: expected finite means and stds > 0, found {n:?}")));
        }
        let roles = self.required_roles();
        for r in roles {
            if !self.onnx.contains_key(*r) {
                return Err(self.bad(format!("field `onnx.{r}`: missing (a {:?} model needs {roles:?})", self.kind)));
            }
        }
        if self.kind == ModelKind::CnnLstm {
            match (self.sequence_length, self.feature_size) {
                (Some(s), Some(f)) if (1..=64).contains(&s) && (1..=4096).contains(&f) => {}
                other => return Err(self.bad(format!("fields `sequence_length`/`feature_size`: expected 1..=64 / 1..=4096, found {other:?}"))),
            }
        }
        Ok(())
    }

    /// Path of an ONNX file named in the metadata (relative to the metadata file).
    pub fn onnx_path(&self, role: &str) -> PathBuf {
        self.path.parent().unwrap_or(Path::new(".")).join(&self.onnx[role].file)
    }
}

/// One ONNX graph with its tract plan, built once at start-up, plus its I/O buffers.
pub struct OnnxModel {
    pub path: PathBuf,
    pub role: &'static str,
    plan: Arc<TypedRunnableModel>,
    input_shapes: Vec<Vec<usize>>,
    output_len: usize,
}

impl std::fmt::Debug for OnnxModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OnnxModel").field("path", &self.path).field("inputs", &self.input_shapes).finish()
    }
}

fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes).iter().map(|b| format!("{b:02x}")).collect()
}

/// The text of a caught panic.
fn panic_text(panic: &(dyn std::any::Any + Send)) -> String {
    panic.downcast_ref::<&str>().map(|s| s.to_string()).or_else(|| panic.downcast_ref::<String>().cloned()).unwrap_or_else(|| "unknown panic".into())
}

/// The tract knobs every plan is built under (see `build_plan`), for the benches to build the
/// runtime's plans: every convolution as lazy im2col, from kernel volume 3 (tract's default 6).
pub const PLAN_KNOBS: [(&str, &str); 1] = [("TRACT_LAZY_IM2COL_MIN_KERNEL", "3")];

/// Store the constant operand of every matrix-vector product (tract's `EinSum`) that holds at
/// least `min_bytes` of f32 weights as f16 instead, in a decluttered model, before it is optimised:
/// tract then picks its mixed-precision kernels (f16 weights packed once, converted to f32 in
/// the kernel with F16C, f32 activations and sums), so a memory-bound product reads half the
/// bytes. Only the weights are rounded (to f16's 11 significant bits); everything else stays
/// f32. Returns the constants changed: name, and bytes as f32 (half that as f16).
pub fn store_weights_f16(model: &mut TypedModel, min_bytes: usize) -> TractResult<Vec<(String, usize)>> {
    use tract_onnx::tract_core::ops::einsum::EinSum;
    use tract_onnx::tract_core::ops::konst::Const;
    let mut changed = Vec::new();
    for id in 0..model.nodes().len() {
        if !model.node(id).op_is::<EinSum>() {
            continue;
        }
        for input in model.node(id).inputs.clone() {
            let Some(konst) = model.node(input.node).op_as::<Const>() else { continue };
            let t = konst.val();
            if t.datum_type() != f32::datum_type() || t.len() * 4 < min_bytes {
                continue;
            }
            // Only a constant that feeds this product alone (nothing else may see f16).
            if model.node(input.node).outputs[0].successors.len() != 1 {
                continue;
            }
            // Only matrix-vector products (batch 1: the other operand's and the output's sizes
            // multiply to the weight's): tract's f16 kernels for matrix-matrix products are
            // narrower than its f32 ones, and such products are not memory-bound (the LSTM's
            // input projection over the window measured 7 % slower with f16 weights).
            let volume = |o: OutletId| model.outlet_fact(o).ok().and_then(|f| f.shape.as_concrete().map(|s| s.iter().product::<usize>()));
            let others: Vec<OutletId> = model.node(id).inputs.iter().copied().filter(|o| *o != input).collect();
            let (Some(out), [other]) = (volume(OutletId::new(id, 0)), others.as_slice()) else { continue };
            if volume(*other).map(|v| v * out) != Some(t.len()) {
                continue;
            }
            let half = Arc::new(t.cast_to::<f16>()?.into_owned());
            // A weight beyond f16's range (65504) would become infinite: keep such a layer f32.
            if half.try_as_plain_ram()?.as_slice::<f16>()?.iter().any(|h| !h.is_finite()) {
                continue;
            }
            let node = model.node_mut(input.node);
            node.op = Box::new(Const::new(half.clone())?);
            node.outputs[0].fact = TypedFact::try_from(half.clone())?;
            changed.push((node.name.clone(), half.len() * 4));
        }
    }
    Ok(changed)
}

/// Parse `bytes` with tract, check the graph's own input/output names, fix the input shapes and
/// build the optimised plan.
fn build_plan(path: &Path, bytes: &[u8], expected_inputs: &[(&str, &[usize])], expected_output: (&str, &[usize]), precision: Precision) -> Result<Arc<TypedRunnableModel>, ModelError> {
    let sig = |what: String, expected: String, found: String| ModelError::Signature { path: path.to_path_buf(), what, expected, found };
    let onnx_err = |e: TractError| ModelError::Onnx { path: path.to_path_buf(), message: format!("{e:#}") };
    let mut model = tract_onnx::onnx().model_for_read(&mut &bytes[..]).map_err(onnx_err)?;
    // The graph itself must have the expected names, in that order.
    let names: Vec<String> = model.input_outlets().map_err(onnx_err)?.iter().map(|o| model.node(o.node).name.clone()).collect();
    let want: Vec<&str> = expected_inputs.iter().map(|(n, _)| *n).collect();
    if names != want {
        return Err(sig("input names".into(), format!("{want:?}"), format!("{names:?}")));
    }
    let out_names: Vec<String> = model.output_outlets().map_err(onnx_err)?.iter().map(|o| model.outlet_label(*o).map(str::to_string).unwrap_or_else(|| model.node(o.node).name.clone())).collect();
    if out_names.len() != 1 || out_names[0] != expected_output.0 {
        return Err(sig("outputs".into(), format!("[{:?}]", expected_output.0), format!("{out_names:?}")));
    }
    for (i, (name, shape)) in expected_inputs.iter().enumerate() {
        model = model.with_input_fact(i, f32::fact(*shape).into()).map_err(|e| sig(format!("input {name:?}"), format!("f32 {shape:?}"), format!("{e:#}")))?;
    }
    // Every convolution as lazy im2col (tract packs the patches inside the matrix product
    // instead of writing the im2col matrix first): the same sums in the same order, bit-identical
    // outputs, and 4.4 % off the extractor, 1.5 % off the CNN on this VM (`cargo bench --bench
    // tract_nodes -- F F@TRACT_LAZY_IM2COL_MIN_KERNEL=3`, interleaved). tract's default keeps
    // eager im2col below a kernel volume of 6, i.e. for our kernels 5 and 3.
    let knobs = KnobScope::new(PLAN_KNOBS).map_err(onnx_err)?;
    let typed = match precision {
        Precision::F16 => knobs
            .enter(|| {
                let mut typed = model.into_typed()?.into_decluttered()?;
                store_weights_f16(&mut typed, F16_MIN_WEIGHT_BYTES)?;
                typed.into_optimized()
            })
            .map_err(onnx_err)?,
        _ => knobs.enter(|| model.into_optimized()).map_err(onnx_err)?,
    };
    let out_fact = typed.output_fact(0).map_err(onnx_err)?.clone();
    let out_shape: Option<Vec<usize>> = out_fact.shape.as_concrete().map(|s| s.to_vec());
    if out_shape.as_deref() != Some(expected_output.1) || out_fact.datum_type != f32::datum_type() {
        return Err(sig(format!("output {:?}", expected_output.0), format!("f32 {:?}", expected_output.1), format!("{:?} {:?}", out_fact.datum_type, out_fact.shape)));
    }
    let plan = knobs.enter(|| typed.into_runnable()).map_err(onnx_err)?;
    Ok(plan)
}

/// Read `meta.onnx[role]`'s file and check it against the metadata (checksum, the signature this
/// runtime feeds): what every backend does before it builds anything. Returns the path and bytes.
fn checked_onnx(meta: &ModelMeta, role: &'static str, expected_inputs: &[(&str, &[usize])], expected_output: (&str, &[usize])) -> Result<(PathBuf, Vec<u8>), ModelError> {
    let spec = meta.onnx.get(role).ok_or_else(|| ModelError::Meta { path: meta.path.clone(), message: format!("field `onnx.{role}`: missing") })?;
    let path = meta.onnx_path(role);
    let bytes = std::fs::read(&path).map_err(|source| ModelError::ReadOnnx { path: path.clone(), source })?;
    let actual = sha256_hex(&bytes);
    if !actual.eq_ignore_ascii_case(&spec.sha256) {
        return Err(ModelError::Checksum { path, meta: meta.path.clone(), expected: spec.sha256.clone(), actual });
    }
    // The metadata must describe the signature this runtime feeds.
    let meta_in: Vec<(&str, &[usize])> = spec.inputs.iter().map(|t| (t.name.as_str(), t.shape.as_slice())).collect();
    if meta_in != expected_inputs {
        return Err(ModelError::Meta { path: meta.path.clone(), message: format!("field `onnx.{role}.inputs`: expected {expected_inputs:?}, found {meta_in:?}") });
    }
    let meta_out: Vec<(&str, &[usize])> = spec.outputs.iter().map(|t| (t.name.as_str(), t.shape.as_slice())).collect();
    if meta_out != [expected_output] {
        return Err(ModelError::Meta { path: meta.path.clone(), message: format!("field `onnx.{role}.outputs`: expected {:?}, found {meta_out:?}", [expected_output]) });
    }
    Ok((path, bytes))
}

/// `meta.onnx[role]` run by `backend`, checked against the metadata and, for onnxruntime, by one
/// run on zero inputs (it checks shapes only when it runs).
pub fn load_network(meta: &ModelMeta, role: &'static str, expected_inputs: &[(&str, &[usize])], expected_output: (&str, &[usize]), backend: Backend) -> Result<Box<dyn Network>, ModelError> {
    match backend {
        Backend::Tract => Ok(Box::new(OnnxModel::load(meta, role, expected_inputs, expected_output)?)),
        Backend::Onnxruntime => load_ort(meta, role, expected_inputs, expected_output),
    }
}

#[cfg(feature = "onnxruntime")]
fn load_ort(meta: &ModelMeta, role: &'static str, expected_inputs: &[(&str, &[usize])], expected_output: (&str, &[usize])) -> Result<Box<dyn Network>, ModelError> {
    let (path, _) = checked_onnx(meta, role, expected_inputs, expected_output)?;
    let bad = |message: String| ModelError::Backend { path: path.clone(), backend: "onnxruntime", message };
    let model = crate::ports::ort_backend::OrtModel::load(&path, role, expected_inputs, expected_output).map_err(bad)?;
    let zeros: Vec<Vec<f32>> = expected_inputs.iter().map(|(_, s)| vec![0.0; s.iter().product()]).collect();
    let ins: Vec<&[f32]> = zeros.iter().map(|v| v.as_slice()).collect();
    let mut out = vec![0f32; expected_output.1.iter().product()];
    model.run(&ins, &mut out).map_err(|e| bad(format!("a run on zero inputs of the expected shapes failed: {}", e.message)))?;
    Ok(Box::new(model))
}

#[cfg(not(feature = "onnxruntime"))]
fn load_ort(meta: &ModelMeta, role: &'static str, _: &[(&str, &[usize])], _: (&str, &[usize])) -> Result<Box<dyn Network>, ModelError> {
    Err(ModelError::Backend { path: meta.onnx_path(role), backend: "onnxruntime", message: "this build has no onnxruntime backend (cargo feature `onnxruntime`)".into() })
}

impl OnnxModel {
    /// Load `meta.onnx[role]`: verify the checksum, the input/output names and shapes, and
    /// build an optimised single-threaded plan for batch 1.
    pub fn load(meta: &ModelMeta, role: &'static str, expected_inputs: &[(&str, &[usize])], expected_output: (&str, &[usize])) -> Result<Self, ModelError> {
        let (path, bytes) = checked_onnx(meta, role, expected_inputs, expected_output)?;
        // tract's ONNX front end can panic on malformed graphs (fuzzing found a corrupted
        // Unsqueeze `axes` that indexes past a shape); a bad file must be an error, not a crash.
        let plan = std::panic::catch_unwind(|| build_plan(&path, &bytes, expected_inputs, expected_output, meta.precision)).unwrap_or_else(|panic| {
            Err(ModelError::Onnx { path: path.clone(), message: format!("malformed graph: tract panicked while building the plan: {}", panic_text(&*panic)) })
        })?;
        Ok(Self {
            path,
            role,
            plan,
            input_shapes: expected_inputs.iter().map(|(_, s)| s.to_vec()).collect(),
            output_len: expected_output.1.iter().product(),
        })
    }

    /// Run the plan on `inputs` (one slice per input, in order) into `out`.
    ///
    /// `plan.run` spawns a fresh state per call: stateful ops (the LSTM) must not carry their
    /// hidden state from one call to the next (see shared REFERENCE.md). Tensor creation and
    /// the run allocate inside tract; the caller's buffers are reused.
    pub fn run(&self, inputs: &[&[f32]], out: &mut [f32]) -> Result<(), InferenceError> {
        let _tract = crate::ports::alloc_probe::Section::enter(crate::ports::alloc_probe::Owner::Tract);
        let err = |e: TractError| InferenceError { model: self.role, message: format!("{e:#}") };
        let mut tv: TVec<TValue> = tvec![];
        for (data, shape) in inputs.iter().zip(&self.input_shapes) {
            tv.push(Tensor::from_shape(shape, data).map_err(err)?.into_tvalue());
        }
        let plan = &self.plan;
        let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(move || plan.run(tv)))
            .map_err(|panic| InferenceError { model: self.role, message: format!("tract panicked: {}", panic_text(&*panic)) })?
            .map_err(err)?;
        let view = result[0].try_as_plain_ram().map_err(err)?;
        let slice = view.as_slice::<f32>().map_err(err)?;
        if slice.len() != self.output_len || out.len() != self.output_len {
            return Err(InferenceError { model: self.role, message: format!("output has {} values, expected {}", slice.len(), self.output_len) });
        }
        out.copy_from_slice(slice);
        Ok(())
    }
}

impl Network for OnnxModel {
    fn run(&self, inputs: &[&[f32]], out: &mut [f32]) -> Result<(), InferenceError> {
        OnnxModel::run(self, inputs, out)
    }
}

/// The CNN described by `meta_path`: metadata checked, ONNX verified and planned (tract).
pub fn load_cnn(meta_path: &Path) -> Result<CnnPolicy, ModelError> {
    load_cnn_with(meta_path, Backend::Tract)
}

/// [`load_cnn`] run by `backend`.
pub fn load_cnn_with(meta_path: &Path, backend: Backend) -> Result<CnnPolicy, ModelError> {
    load_cnn_on(meta_path, Engine::f32(backend))
}

/// [`load_cnn`] with the graphs `engine` says (backend and precision).
pub fn load_cnn_on(meta_path: &Path, engine: Engine) -> Result<CnnPolicy, ModelError> {
    let (policy, _) = load_cnn_with_meta(meta_path, engine)?;
    Ok(policy)
}

fn load_cnn_with_meta(meta_path: &Path, engine: Engine) -> Result<(CnnPolicy, ModelMeta), ModelError> {
    let backend = engine.backend;
    let meta = ModelMeta::load_as(meta_path, engine)?;
    if meta.kind != ModelKind::Cnn {
        return Err(ModelError::Meta { path: meta.path.clone(), message: format!("field `kind`: expected \"cnn\", found {:?}", meta.kind) });
    }
    // A third input named `velocity` is the measured (v, ω) (nets.CNN velocity_input).
    let takes_velocity = meta.onnx.get("model").is_some_and(|m| m.inputs.len() == 3 && m.inputs[2].name == "velocity");
    let plain: &[(&str, &[usize])] = &[("lidar", &[1, BEAMS]), ("goal", &[1, 3])];
    let with_velocity: &[(&str, &[usize])] = &[("lidar", &[1, BEAMS]), ("goal", &[1, 3]), ("velocity", &[1, 2])];
    let model = load_network(&meta, "model", if takes_velocity { with_velocity } else { plain }, ("cmd", &[1, 2]), backend)?;
    meta.refuse_int8_without_vnni()?;
    let pre = Preprocessor::new(&meta.lidar, &meta.normalization);
    let policy = CnnPolicy::new(model, pre);
    Ok((if takes_velocity { policy.with_velocity_input() } else { policy }, meta))
}

/// The CNN-LSTM described by `meta_path` with the one-graph head; `cnn_meta` is required for
/// [`StartupStrategy::CnnFallback`].
pub fn load_cnn_lstm(meta_path: &Path, startup: StartupStrategy, cnn_meta: Option<&Path>) -> Result<CnnLstmPolicy, ModelError> {
    load_cnn_lstm_with(meta_path, startup, cnn_meta, HeadMode::Full, Backend::Tract)
}

/// [`load_cnn_lstm`] with the head run as `head` says ([`HeadMode::Split`] needs the
/// `head_project` and `head_recurrent` graphs in the metadata), by `backend` (the CNN fallback too).
pub fn load_cnn_lstm_with(meta_path: &Path, startup: StartupStrategy, cnn_meta: Option<&Path>, head: HeadMode, backend: Backend) -> Result<CnnLstmPolicy, ModelError> {
    load_cnn_lstm_on(meta_path, startup, cnn_meta, head, Engine::f32(backend))
}

/// [`load_cnn_lstm_with`] with the graphs `engine` says; the CNN fallback runs on the same engine.
pub fn load_cnn_lstm_on(meta_path: &Path, startup: StartupStrategy, cnn_meta: Option<&Path>, head: HeadMode, engine: Engine) -> Result<CnnLstmPolicy, ModelError> {
    let (policy, _) = load_cnn_lstm_with_meta(meta_path, startup, cnn_meta, head, engine)?;
    Ok(policy)
}

/// The split head's two graphs, checked against the shapes this runtime feeds.
/// Both split-head graphs are named in the metadata, else the refusal that says how to add them
/// (the graph-run and the Rust-recurrence split heads need the same two).
fn require_split_graphs(meta: &ModelMeta) -> Result<(), ModelError> {
    for role in ["head_project", "head_recurrent"] {
        if !meta.onnx.contains_key(role) {
            return Err(ModelError::Meta {
                path: meta.path.clone(),
                message: format!("field `onnx.{role}`: missing, and the split head needs it (add it with `python -m e2enav_train.export --add-head-split {}`, or set policy.head = \"full\")", meta.path.display()),
            });
        }
    }
    Ok(())
}

fn load_split_head(meta: &ModelMeta, backend: Backend) -> Result<SplitHead, ModelError> {
    require_split_graphs(meta)?;
    let project = load_network(meta, "head_project", &[("features", &[1, FEATURES])], ("gates", &[1, 2 * GATES]), backend)?;
    let recurrent = load_network(meta, "head_recurrent", &[("fw_gates", &[1, SEQ_LEN, GATES]), ("bw_gates", &[1, GATES])], ("cmd", &[1, 2]), backend)?;
    Ok(SplitHead { project, recurrent, native: false })
}

/// `head_recurrent`'s weights, read out of its ONNX file (checksum and signature checked like
/// any graph), for the Rust recurrence: the initializers `w_hh_t`, `out.0.weight`,
/// `out.0.bias`, `out.2.weight`, `out.2.bias` and the LeakyRelu node's `alpha`, the names
/// `HeadRecurrence` exports (`models/e2enav_train/nets.py`).
pub fn load_recurrent_weights(meta: &ModelMeta) -> Result<crate::core::lstm_head::RecurrentHeadWeights, ModelError> {
    use tract_onnx::prelude::Framework;
    let (path, _) = checked_onnx(meta, "head_recurrent", &[("fw_gates", &[1, SEQ_LEN, GATES]), ("bw_gates", &[1, GATES])], ("cmd", &[1, 2]))?;
    let bad = |message: String| ModelError::Onnx { path: path.clone(), message };
    let proto = tract_onnx::onnx().proto_model_for_path(&path).map_err(|e| bad(format!("cannot decode: {e}")))?;
    let graph = proto.graph.as_ref().ok_or_else(|| bad("no graph".into()))?;
    let tensor = |name: &'static str| -> Result<Vec<f32>, ModelError> {
        let t = graph.initializer.iter().find(|t| t.name == name).ok_or_else(|| bad(format!("initializer `{name}`: missing (the Rust recurrence reads the weights HeadRecurrence exports)")))?;
        // TensorProto.DataType FLOAT = 1; data in raw_data (little-endian) or float_data.
        if t.data_type != 1 {
            return Err(bad(format!("initializer `{name}`: data type {}, expected 1 (float)", t.data_type)));
        }
        if !t.raw_data.is_empty() {
            if t.raw_data.len() % 4 != 0 {
                return Err(bad(format!("initializer `{name}`: {} raw bytes, not a whole number of floats", t.raw_data.len())));
            }
            Ok(t.raw_data.chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect())
        } else {
            Ok(t.float_data.clone())
        }
    };
    let leaky: Vec<_> = graph.node.iter().filter(|n| n.op_type == "LeakyRelu").collect();
    let [node] = leaky.as_slice() else {
        return Err(bad(format!("{} LeakyRelu nodes, expected 1 (the output MLP's)", leaky.len())));
    };
    // ONNX's default alpha is 0.01 when the attribute is absent.
    let leaky_slope = node.attribute.iter().find(|a| a.name == "alpha").map_or(0.01, |a| a.f);
    Ok(crate::core::lstm_head::RecurrentHeadWeights { w_hh_t: tensor("w_hh_t")?, w1: tensor("out.0.weight")?, b1: tensor("out.0.bias")?, w2: tensor("out.2.weight")?, b2: tensor("out.2.bias")?, leaky_slope })
}

/// Bytes of an ONNX file's initializers (its weights, as stored: f32, or int8 with their scales):
/// what one run of the graph reads. For the benches' tables.
pub fn initializer_bytes(path: &Path) -> Result<usize, ModelError> {
    use tract_onnx::prelude::Framework;
    let proto = tract_onnx::onnx().proto_model_for_path(path).map_err(|e| ModelError::Onnx { path: path.to_path_buf(), message: format!("cannot decode: {e}") })?;
    let graph = proto.graph.as_ref().ok_or_else(|| ModelError::Onnx { path: path.to_path_buf(), message: "no graph".into() })?;
    // TensorProto data types: 1 float (4 bytes), 2 uint8, 3 int8 (1), 6 int32 (4), 7 int64 (8).
    let size = |t: &tract_onnx::pb::TensorProto| -> usize {
        if !t.raw_data.is_empty() {
            return t.raw_data.len();
        }
        t.float_data.len() * 4 + t.int32_data.len() * if t.data_type == 2 || t.data_type == 3 { 1 } else { 4 } + t.int64_data.len() * 8
    };
    Ok(graph.initializer.iter().map(size).sum())
}

/// The split head with its recurrent part in Rust; `head_project` runs on `backend`.
fn load_native_split_head(meta: &ModelMeta, backend: Backend) -> Result<SplitHead, ModelError> {
    require_split_graphs(meta)?;
    let project = load_network(meta, "head_project", &[("features", &[1, FEATURES])], ("gates", &[1, 2 * GATES]), backend)?;
    let weights = load_recurrent_weights(meta)?;
    let head = crate::core::lstm_head::RecurrentHead::new(weights).map_err(|e| ModelError::Onnx { path: meta.onnx_path("head_recurrent"), message: e.to_string() })?;
    Ok(SplitHead { project, recurrent: Box::new(head), native: true })
}

fn load_cnn_lstm_with_meta(meta_path: &Path, startup: StartupStrategy, cnn_meta: Option<&Path>, head_mode: HeadMode, engine: Engine) -> Result<(CnnLstmPolicy, ModelMeta), ModelError> {
    let backend = engine.backend;
    let meta = ModelMeta::load_as(meta_path, engine)?;
    if meta.precision == Precision::Int8 && head_mode != HeadMode::Full {
        return Err(ModelError::Meta {
            path: meta.path.clone(),
            message: format!("policy.head = {:?} needs the split head's graphs, which the {} variant does not have: set policy.head = \"full\"", head_mode.name(), meta.precision.name()),
        });
    }
    if meta.kind != ModelKind::CnnLstm {
        return Err(ModelError::Meta { path: meta.path.clone(), message: format!("field `kind`: expected \"cnn_lstm\", found {:?}", meta.kind) });
    }
    if meta.sequence_length != Some(SEQ_LEN) || meta.feature_size != Some(FEATURES) {
        return Err(ModelError::Meta {
            path: meta.path.clone(),
            message: format!("fields `sequence_length`/`feature_size`: this runtime is built for {SEQ_LEN} × {FEATURES}, found {:?} × {:?}", meta.sequence_length, meta.feature_size),
        });
    }
    let extractor = load_network(&meta, "extractor", &[("lidar", &[1, BEAMS]), ("goal", &[1, 3])], ("features", &[1, FEATURES]), backend)?;
    let head = load_network(&meta, "head", &[("features", &[1, SEQ_LEN, FEATURES])], ("cmd", &[1, 2]), backend)?;
    let fallback = match (startup, cnn_meta) {
        (StartupStrategy::CnnFallback, Some(p)) => Some(load_cnn_on(p, engine)?),
        (StartupStrategy::CnnFallback, None) => return Err(ModelError::Meta { path: meta.path.clone(), message: "start-up strategy `cnn_fallback` needs a CNN model (policy.startup_cnn_model, else policy.cnn_model)".into() }),
        (StartupStrategy::RepeatFirst, _) => None,
    };
    meta.refuse_int8_without_vnni()?;
    let pre = Preprocessor::new(&meta.lidar, &meta.normalization);
    let mut policy = CnnLstmPolicy::new(extractor, head, pre, startup, fallback);
    match head_mode {
        HeadMode::Full => {}
        HeadMode::Split => policy = policy.with_split_head(load_split_head(&meta, backend)?),
        HeadMode::SplitNative => policy = policy.with_split_head(load_native_split_head(&meta, backend)?),
    }
    Ok((policy, meta))
}

/// The model metadata files the config's policy loads (the CNN-LSTM's, and its start-up CNN's,
/// `policy.startup_cnn_model`, which is `policy.cnn_model` unless set).
pub fn configured_models(cfg: &Config) -> Vec<&Path> {
    match (cfg.policy, cfg.startup) {
        (PolicyKind::Cnn, _) => vec![&cfg.cnn_model],
        (PolicyKind::CnnLstm, StartupStrategy::CnnFallback) => vec![&cfg.cnn_lstm_model, cfg.startup_cnn()],
        (PolicyKind::CnnLstm, StartupStrategy::RepeatFirst) => vec![&cfg.cnn_lstm_model],
    }
}

/// Load the configured policy (tract plans built here, once) and the scan geometry it was
/// trained on. Metadata of an untrained export is refused unless `cfg.allow_untrained`.
pub fn load_policy(cfg: &Config) -> Result<(Box<dyn Policy>, ScanGeometry), ModelError> {
    if !cfg.allow_untrained {
        for m in configured_models(cfg) {
            if !ModelMeta::load(m)?.trained {
                return Err(ModelError::Untrained { path: m.to_path_buf() });
            }
        }
    }
    let geometry = |meta: &ModelMeta| ScanGeometry { angle_min: meta.lidar.angle_min as f32, angle_increment: meta.lidar.angle_increment as f32 };
    match cfg.policy {
        PolicyKind::Cnn => {
            let (p, meta) = load_cnn_with_meta(&cfg.cnn_model, cfg.engine())?;
            Ok((Box::new(p), geometry(&meta)))
        }
        PolicyKind::CnnLstm => {
            let (p, meta) = load_cnn_lstm_with_meta(&cfg.cnn_lstm_model, cfg.startup, Some(cfg.startup_cnn()), cfg.head, cfg.engine())?;
            Ok((Box::new(p.with_cnn_blend(cfg.cnn_blend)), geometry(&meta)))
        }
    }
}

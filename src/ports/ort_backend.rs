//! The optional onnxruntime backend (`policy.backend = "onnxruntime"`, cargo feature
//! `onnxruntime`): the same ONNX files, checked against the same metadata, run by onnxruntime
//! instead of tract. The shared library is loaded at run time (ort's `load-dynamic`) from
//! `ORT_DYLIB_PATH` or the pip wheel (`pip install onnxruntime==1.32.0`), so nothing links against
//! it and nothing is downloaded; without it loading fails with an error saying where it looked.

use std::path::{Path, PathBuf};
use std::sync::{Mutex, OnceLock};

use ort::session::builder::GraphOptimizationLevel;
use ort::session::Session;
use ort::value::TensorRef;

use crate::core::policy::{InferenceError, Network};

/// Where onnxruntime's shared library is: `ORT_DYLIB_PATH`, else the pip wheel's `capi/` folder
/// as `python3` reports it.
pub fn find_onnxruntime() -> Option<PathBuf> {
    if let Some(p) = std::env::var_os("ORT_DYLIB_PATH") {
        return Some(PathBuf::from(p));
    }
    let out = std::process::Command::new("python3")
        .args(["-c", "import onnxruntime, os; print(os.path.join(os.path.dirname(onnxruntime.__file__), 'capi'))"])
        .output()
        .ok()?;
    let dir = PathBuf::from(String::from_utf8(out.stdout).ok()?.trim());
    std::fs::read_dir(&dir).ok()?.filter_map(|e| e.ok()).map(|e| e.path()).find(|p| p.file_name().and_then(|n| n.to_str()).is_some_and(|n| n.starts_with("libonnxruntime.so")))
}

/// The process-wide onnxruntime environment, created on first use.
fn environment() -> Result<ort::environment::Environment, String> {
    static ENV: OnceLock<Result<ort::environment::Environment, String>> = OnceLock::new();
    ENV.get_or_init(|| {
        let lib = find_onnxruntime().ok_or_else(|| "onnxruntime's shared library not found: set ORT_DYLIB_PATH or `pip install onnxruntime==1.32.0`".to_string())?;
        ort::init_from(&lib).map_err(|e| format!("loading {}: {e}", lib.display()))?.with_name("e2enav").build().map_err(|e| format!("onnxruntime environment from {}: {e}", lib.display()))
    })
    .clone()
}

/// One ONNX graph in an onnxruntime session (one thread, no spinning: the loop idles 200 ms
/// between ticks), with the input shapes it is fed.
pub struct OrtModel {
    pub path: PathBuf,
    pub role: &'static str,
    session: Mutex<Session>,
    inputs: Vec<(String, Vec<usize>)>,
    output_len: usize,
}

impl OrtModel {
    /// Open `path` and check its input names (in order) and its single output name; shapes are
    /// checked on the first run by onnxruntime itself (the caller runs one at load).
    pub fn load(path: &Path, role: &'static str, expected_inputs: &[(&str, &[usize])], expected_output: (&str, &[usize])) -> Result<Self, String> {
        let env = environment()?;
        let build = || -> ort::Result<Session> {
            Session::builder(&env)?
                .with_intra_threads(1)?
                .with_inter_threads(1)?
                .with_parallel_execution(false)?
                .with_intra_op_spinning(false)?
                .with_optimization_level(GraphOptimizationLevel::Level3)?
                .commit_from_file(path)
        };
        let session = build().map_err(|e| format!("onnxruntime cannot load it: {e}"))?;
        let names: Vec<&str> = session.inputs().iter().map(|o| o.name()).collect();
        let want: Vec<&str> = expected_inputs.iter().map(|(n, _)| *n).collect();
        if names != want {
            return Err(format!("input names: expected {want:?}, found {names:?}"));
        }
        let outs: Vec<&str> = session.outputs().iter().map(|o| o.name()).collect();
        if outs != [expected_output.0] {
            return Err(format!("outputs: expected [{:?}], found {outs:?}", expected_output.0));
        }
        Ok(Self {
            path: path.to_path_buf(),
            role,
            session: Mutex::new(session),
            inputs: expected_inputs.iter().map(|(n, s)| (n.to_string(), s.to_vec())).collect(),
            output_len: expected_output.1.iter().product(),
        })
    }
}

impl Network for OrtModel {
    fn run(&self, inputs: &[&[f32]], out: &mut [f32]) -> Result<(), InferenceError> {
        let _section = crate::ports::alloc_probe::Section::enter(crate::ports::alloc_probe::Owner::Tract);
        let err = |e: String| InferenceError { model: self.role, message: e };
        if inputs.len() != self.inputs.len() {
            return Err(err(format!("{} inputs given, expected {}", inputs.len(), self.inputs.len())));
        }
        let mut values: Vec<(std::borrow::Cow<'_, str>, ort::session::SessionInputValue<'_>)> = Vec::with_capacity(inputs.len());
        for (data, (name, shape)) in inputs.iter().zip(&self.inputs) {
            let t = TensorRef::from_array_view((shape.as_slice(), *data)).map_err(|e| err(format!("input {name:?}: {e}")))?;
            values.push((name.as_str().into(), t.into()));
        }
        let mut session = self.session.lock().map_err(|_| err("session lock poisoned by an earlier panic".into()))?;
        let outputs = session.run(values).map_err(|e| err(format!("onnxruntime: {e}")))?;
        let (_, data) = outputs[0].try_extract_tensor::<f32>().map_err(|e| err(format!("output: {e}")))?;
        if data.len() != self.output_len || out.len() != self.output_len {
            return Err(err(format!("output has {} values, expected {}", data.len(), self.output_len)));
        }
        out.copy_from_slice(data);
        Ok(())
    }
}

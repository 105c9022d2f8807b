//! The CNN-LSTM head's per-tick recurrent part in Rust (nalgebra), the same numbers as the
//! exported `head_recurrent` graph (`models/e2enav_train/nets.py`, `HeadRecurrence`):
//!
//! - forward LSTM over the 8 projected frames (oldest first): step 0 from h = c = 0, so its
//!   gates are the frame's projection alone; each later step adds `W_hh · h`;
//! - one backward cell step from the newest frame's backward gates (zero state);
//! - the output MLP on `[h_fw, h_bw]`: Linear(512 → 128), LeakyReLU, Linear(128 → 2).
//!
//! Gate order i, f, g, o (PyTorch's). Why in Rust: the graph is ~100 small ops (the 8 steps
//! unrolled), and an engine's per-op overhead is most of its 3.8 MFLOP's time; here it is 7
//! matrix–vector products over a 1 MiB matrix that stays in L2. Pure: no IPC, no clock; the
//! weights come in from `ports::model`, which reads them out of the same ONNX file.

use std::cell::RefCell;

use nalgebra::{DMatrix, DVector};

use crate::core::policy::{InferenceError, Network, GATES, HIDDEN, SEQ_LEN};

/// Output MLP width.
pub const MLP_HIDDEN: usize = 128;

/// Why a set of weights cannot be a recurrent head.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum HeadWeightsError {
    #[error("weight `{name}` has {got} values, expected {expected} ({shape})")]
    Size { name: &'static str, got: usize, expected: usize, shape: &'static str },
    #[error("weight `{name}` holds a non-finite value at index {index}")]
    NonFinite { name: &'static str, index: usize },
    #[error("LeakyReLU slope {0} is not a finite number in [0, 1)")]
    Slope(f32),
}

/// The weights, row-major as PyTorch stores them.
#[derive(Debug, Clone)]
pub struct RecurrentHeadWeights {
    /// `w_hh_t` [HIDDEN, GATES] (the forward LSTM's `weight_hh_l0`, transposed).
    pub w_hh_t: Vec<f32>,
    /// `out.0.weight` [128, 512], `out.0.bias` [128].
    pub w1: Vec<f32>,
    pub b1: Vec<f32>,
    /// `out.2.weight` [2, 128], `out.2.bias` [2].
    pub w2: Vec<f32>,
    pub b2: Vec<f32>,
    pub leaky_slope: f32,
}

struct Scratch {
    gates: DVector<f32>,
    h: DVector<f32>,
    c: DVector<f32>,
    /// [h_fw, h_bw]
    hh: DVector<f32>,
    y1: DVector<f32>,
    y2: DVector<f32>,
}

/// The recurrent head, built once; a run allocates nothing.
pub struct RecurrentHead {
    /// `W_hh` [GATES × HIDDEN]: `w_hh_t`'s row-major bytes are this matrix column-major.
    w_hh: DMatrix<f32>,
    w1: DMatrix<f32>,
    b1: DVector<f32>,
    w2: DMatrix<f32>,
    b2: DVector<f32>,
    slope: f32,
    scratch: RefCell<Scratch>,
}

#[inline(always)]
fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

/// One LSTM cell step on `gates` (i, f, g, o) with cell state `c` (None: zero state), writing h.
#[inline(always)]
fn cell(gates: &[f32], c: &mut [f32], zero_state: bool, h: &mut [f32]) {
    let (i, rest) = gates.split_at(HIDDEN);
    let (f, rest) = rest.split_at(HIDDEN);
    let (g, o) = rest.split_at(HIDDEN);
    for k in 0..HIDDEN {
        let ig = sigmoid(i[k]) * g[k].tanh();
        c[k] = if zero_state { ig } else { sigmoid(f[k]) * c[k] + ig };
        h[k] = sigmoid(o[k]) * c[k].tanh();
    }
}

impl RecurrentHead {
    pub fn new(w: RecurrentHeadWeights) -> Result<Self, HeadWeightsError> {
        let check = |name: &'static str, v: &[f32], expected: usize, shape: &'static str| -> Result<(), HeadWeightsError> {
            if v.len() != expected {
                return Err(HeadWeightsError::Size { name, got: v.len(), expected, shape });
            }
            match v.iter().position(|x| !x.is_finite()) {
                Some(index) => Err(HeadWeightsError::NonFinite { name, index }),
                None => Ok(()),
            }
        };
        check("w_hh_t", &w.w_hh_t, HIDDEN * GATES, "[256, 1024]")?;
        check("out.0.weight", &w.w1, MLP_HIDDEN * 2 * HIDDEN, "[128, 512]")?;
        check("out.0.bias", &w.b1, MLP_HIDDEN, "[128]")?;
        check("out.2.weight", &w.w2, 2 * MLP_HIDDEN, "[2, 128]")?;
        check("out.2.bias", &w.b2, 2, "[2]")?;
        if !(w.leaky_slope.is_finite() && (0.0..1.0).contains(&w.leaky_slope)) {
            return Err(HeadWeightsError::Slope(w.leaky_slope));
        }
        Ok(Self {
            w_hh: DMatrix::from_column_slice(GATES, HIDDEN, &w.w_hh_t),
            w1: DMatrix::from_row_slice(MLP_HIDDEN, 2 * HIDDEN, &w.w1),
            b1: DVector::from_vec(w.b1),
            w2: DMatrix::from_row_slice(2, MLP_HIDDEN, &w.w2),
            b2: DVector::from_vec(w.b2),
            slope: w.leaky_slope,
            scratch: RefCell::new(Scratch {
                gates: DVector::zeros(GATES),
                h: DVector::zeros(HIDDEN),
                c: DVector::zeros(HIDDEN),
                hh: DVector::zeros(2 * HIDDEN),
                y1: DVector::zeros(MLP_HIDDEN),
                y2: DVector::zeros(2),
            }),
        })
    }

    /// fw_gates [SEQ_LEN × GATES] (oldest first), bw_gates [GATES] → normalised (v, ω).
    pub fn run_window(&self, fw_gates: &[f32], bw_gates: &[f32], out: &mut [f32]) -> Result<(), InferenceError> {
        let bad = |message: String| InferenceError { model: "head_recurrent", message };
        if fw_gates.len() != SEQ_LEN * GATES || bw_gates.len() != GATES || out.len() != 2 {
            return Err(bad(format!("inputs of {} and {} values and an output of {}, expected {}, {} and 2", fw_gates.len(), bw_gates.len(), out.len(), SEQ_LEN * GATES, GATES)));
        }
        let mut guard = self.scratch.try_borrow_mut().map_err(|_| bad("re-entered while running".into()))?;
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
            // SAFETY: this CPU has AVX2 and FMA, checked just above.
            unsafe { self.compute_avx2(&mut guard, fw_gates, bw_gates, out) };
            return Ok(());
        }
        self.compute(&mut guard, fw_gates, bw_gates, out);
        Ok(())
    }

    /// [`Self::compute`] compiled for AVX2 + FMA. Not only for speed: the engines' AVX-512
    /// kernels that run just before leave the vector registers' upper halves dirty, and
    /// baseline (SSE) code after them ran 4.8× slower than on its own (0.33 → 1.58 ms,
    /// measured alternating with tract's `head_recurrent`); VEX-encoded code has no such
    /// penalty, and the compiler clears the upper halves before it calls libm.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn compute_avx2(&self, s: &mut Scratch, fw_gates: &[f32], bw_gates: &[f32], out: &mut [f32]) {
        self.compute(s, fw_gates, bw_gates, out)
    }

    /// The recurrence on checked inputs.
    #[inline(always)]
    fn compute(&self, s: &mut Scratch, fw_gates: &[f32], bw_gates: &[f32], out: &mut [f32]) {
        for (t, frame) in fw_gates.chunks_exact(GATES).enumerate() {
            s.gates.as_mut_slice().copy_from_slice(frame);
            if t > 0 {
                // gates += W_hh · h, one contiguous column at a time. Not nalgebra's `gemv`:
                // with a dynamic matrix its strides are run-time values and its inner loop does
                // not vectorise (measured 6.5× slower than tract's graph, vs_onnxruntime bench);
                // over the columns' slices the same axpy does.
                let g = s.gates.as_mut_slice();
                for (k, &hk) in s.h.iter().enumerate() {
                    for (gj, wj) in g.iter_mut().zip(self.w_hh.column(k).as_slice()) {
                        *gj += wj * hk;
                    }
                }
            }
            cell(s.gates.as_slice(), s.c.as_mut_slice(), t == 0, s.h.as_mut_slice());
        }
        s.hh.as_mut_slice()[..HIDDEN].copy_from_slice(s.h.as_slice());
        // The backward direction's one step from zero state, into the second half.
        let mut c_bw = [0f32; HIDDEN];
        cell(bw_gates, &mut c_bw, true, &mut s.hh.as_mut_slice()[HIDDEN..]);
        s.y1.copy_from(&self.b1);
        s.y1.gemv(1.0, &self.w1, &s.hh, 1.0);
        for y in s.y1.iter_mut() {
            if *y < 0.0 {
                *y *= self.slope;
            }
        }
        s.y2.copy_from(&self.b2);
        s.y2.gemv(1.0, &self.w2, &s.y1, 1.0);
        out.copy_from_slice(s.y2.as_slice());
    }
}

impl Network for RecurrentHead {
    fn run(&self, inputs: &[&[f32]], out: &mut [f32]) -> Result<(), InferenceError> {
        match inputs {
            [fw, bw] => self.run_window(fw, bw, out),
            _ => Err(InferenceError { model: "head_recurrent", message: format!("{} inputs, expected 2 (fw_gates, bw_gates)", inputs.len()) }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Small deterministic weights (a hash of the index), in the shipped shapes.
    fn weights() -> RecurrentHeadWeights {
        let v = |n: usize, seed: u32, scale: f32| -> Vec<f32> { (0..n).map(|i| ((i as u32).wrapping_mul(2_654_435_761).wrapping_add(seed) >> 8) as f32 / (1u32 << 24) as f32 * 2.0 - 1.0).map(|x| x * scale).collect() };
        RecurrentHeadWeights { w_hh_t: v(HIDDEN * GATES, 1, 0.06), w1: v(MLP_HIDDEN * 512, 2, 0.05), b1: v(MLP_HIDDEN, 3, 0.1), w2: v(256, 4, 0.1), b2: v(2, 5, 0.1), leaky_slope: 0.01 }
    }

    /// The same computation written out in scalars (row-major weights, no nalgebra).
    fn reference(w: &RecurrentHeadWeights, fw: &[f32], bw: &[f32]) -> [f32; 2] {
        let (mut h, mut c) = (vec![0f32; HIDDEN], vec![0f32; HIDDEN]);
        for t in 0..SEQ_LEN {
            let mut g: Vec<f32> = fw[t * GATES..(t + 1) * GATES].to_vec();
            if t > 0 {
                for (j, gj) in g.iter_mut().enumerate() {
                    *gj += (0..HIDDEN).map(|k| h[k] * w.w_hh_t[k * GATES + j]).sum::<f32>();
                }
            }
            let mut hn = vec![0f32; HIDDEN];
            cell(&g, &mut c, t == 0, &mut hn);
            h = hn;
        }
        let mut hb = vec![0f32; HIDDEN];
        cell(bw, &mut vec![0f32; HIDDEN], true, &mut hb);
        let x: Vec<f32> = h.into_iter().chain(hb).collect();
        let y1: Vec<f32> = (0..MLP_HIDDEN).map(|r| w.b1[r] + (0..512).map(|k| w.w1[r * 512 + k] * x[k]).sum::<f32>()).map(|y| if y < 0.0 { y * w.leaky_slope } else { y }).collect();
        std::array::from_fn(|r| w.b2[r] + (0..MLP_HIDDEN).map(|k| w.w2[r * MLP_HIDDEN + k] * y1[k]).sum::<f32>())
    }

    #[test]
    fn matches_the_scalar_definition() {
        let w = weights();
        let head = RecurrentHead::new(w.clone()).unwrap();
        let fw: Vec<f32> = (0..SEQ_LEN * GATES).map(|i| ((i * 37 % 101) as f32 / 50.0) - 1.0).collect();
        let bw: Vec<f32> = (0..GATES).map(|i| ((i * 13 % 53) as f32 / 26.0) - 1.0).collect();
        let mut out = [0f32; 2];
        head.run(&[&fw, &bw], &mut out).unwrap();
        let want = reference(&w, &fw, &bw);
        for k in 0..2 {
            assert!((out[k] - want[k]).abs() <= 1e-5, "output {k}: {} vs {}", out[k], want[k]);
        }
        // A second run on the same inputs gives the same answer (no state carried over).
        let mut again = [0f32; 2];
        head.run(&[&fw, &bw], &mut again).unwrap();
        assert_eq!(out, again);
    }

    #[test]
    fn bad_weights_and_inputs_are_refused_by_name() {
        let mut w = weights();
        w.b1.pop();
        assert_eq!(RecurrentHead::new(w).err().unwrap().to_string(), "weight `out.0.bias` has 127 values, expected 128 ([128])");
        let mut w = weights();
        w.w_hh_t[5] = f32::NAN;
        assert_eq!(RecurrentHead::new(w).err().unwrap(), HeadWeightsError::NonFinite { name: "w_hh_t", index: 5 });
        let head = RecurrentHead::new(weights()).unwrap();
        let err = head.run(&[&[0.0; 10], &[0.0; GATES]], &mut [0.0; 2]).unwrap_err();
        assert!(err.message.contains("expected 8192, 1024 and 2"), "{err}");
    }
}

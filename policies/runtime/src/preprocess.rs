//! From each camera's native frame to the bundle's input tensor: crop (for
//! [`ResizeRule::CenterCrop`]), resize, scale to `[0, 1]`, normalise per channel, and lay out
//! as NCHW, all cameras written straight into one batched buffer.
//!
//! Resizing is separable and antialiased: each output pixel averages the input under a
//! triangle filter as wide as the scale factor (PIL's bilinear resampling, which torchvision's
//! `Resize(antialias=True)` and `F.interpolate(mode="bilinear", antialias=True)` follow), so a
//! policy sees at inference what `policies/tools/export.py`'s `preprocess` gives it in
//! training. The filter taps depend only on the sizes, so they are computed once per native
//! size and reused.

use srt_core::camera::{CameraFrame, PixelFormat};
use thiserror::Error;

use crate::manifest::{CameraInput, ResizeRule};

/// A frame that cannot be fed to the policy.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum PreprocessError {
    /// A camera the policy takes has no frame.
    #[error("no frame from {feature}, which the policy takes as input {index}")]
    Missing {
        /// The camera's feature name.
        feature: String,
        /// Its place among the inputs.
        index: usize,
    },
    /// The frame's pixel buffer does not match its size.
    #[error("the frame from {feature} is {width}×{height} but holds {bytes} bytes")]
    BadFrame {
        /// The camera's feature name.
        feature: String,
        /// Width, pixels.
        width: u32,
        /// Height, pixels.
        height: u32,
        /// Bytes it holds.
        bytes: usize,
    },
    /// The output buffer has the wrong length.
    #[error("the input tensor needs {expected} numbers, the buffer has {found}")]
    Output {
        /// Needed.
        expected: usize,
        /// Given.
        found: usize,
    },
}

/// Taps of one output coordinate: the first input index and the weights from there.
#[derive(Debug, Clone, PartialEq)]
struct Taps {
    start: Vec<usize>,
    len: Vec<usize>,
    weights: Vec<f32>,
    /// Weights per output coordinate (the longest tap list).
    stride: usize,
}

impl Taps {
    /// Taps from `in_len` input samples starting at `offset` (a crop) to `out_len` outputs.
    fn new(offset: usize, in_len: usize, out_len: usize) -> Taps {
        let scale = in_len as f64 / out_len as f64;
        let filter_scale = scale.max(1.0);
        let support = filter_scale;
        let stride = (support * 2.0).ceil() as usize + 1;
        let mut start = Vec::with_capacity(out_len);
        let mut len = Vec::with_capacity(out_len);
        let mut weights = vec![0.0f32; out_len * stride];
        for i in 0..out_len {
            let center = (i as f64 + 0.5) * scale;
            let lo = ((center - support + 0.5).floor().max(0.0)) as usize;
            let hi = ((center + support + 0.5).floor() as usize).min(in_len);
            let n = hi.saturating_sub(lo).min(stride);
            let mut w: Vec<f64> = (0..n)
                .map(|k| {
                    let x = ((lo + k) as f64 + 0.5 - center) / filter_scale;
                    (1.0 - x.abs()).max(0.0)
                })
                .collect();
            let total: f64 = w.iter().sum();
            if total > 0.0 {
                for v in &mut w {
                    *v /= total;
                }
            }
            for (k, v) in w.iter().enumerate() {
                weights[i * stride + k] = *v as f32;
            }
            start.push(offset + lo);
            len.push(n);
        }
        Taps {
            start,
            len,
            weights,
            stride,
        }
    }
}

/// The crop and the taps for one native size.
#[derive(Debug, Clone, PartialEq)]
struct Plan {
    native: (u32, u32),
    columns: Taps,
    rows: Taps,
}

impl Plan {
    fn new(input: &CameraInput, width: u32, height: u32) -> Plan {
        let (w, h) = (width as usize, height as usize);
        let (out_w, out_h) = (input.width as usize, input.height as usize);
        let (crop_x, crop_w, crop_y, crop_h) = match input.resize {
            ResizeRule::Stretch => (0, w, 0, h),
            ResizeRule::CenterCrop => {
                // The largest centred window with the input's aspect ratio.
                let target = out_w as f64 / out_h as f64;
                if w as f64 / h as f64 > target {
                    let cw = ((h as f64 * target).round() as usize).clamp(1, w);
                    ((w - cw) / 2, cw, 0, h)
                } else {
                    let ch = ((w as f64 / target).round() as usize).clamp(1, h);
                    (0, w, (h - ch) / 2, ch)
                }
            }
        };
        Plan {
            native: (width, height),
            columns: Taps::new(crop_x, crop_w, out_w),
            rows: Taps::new(crop_y, crop_h, out_h),
        }
    }
}

/// Turns frames into a bundle's input tensor; keeps its filter taps between queries.
///
/// With more than one thread ([`Preprocessor::with_threads`]) the cameras are shared out
/// among scoped worker threads (named `srt-preprocess-N`), largest frames first, each
/// writing its own cameras' blocks of the tensor: the inference thread is otherwise the only
/// one working while it prepares a query, and ONNX Runtime's threads are idle then.
#[derive(Debug, Clone)]
pub struct Preprocessor {
    inputs: Vec<CameraInput>,
    plans: Vec<Option<Plan>>,
    /// One resized row pass per worker, per channel: `out_w × native_h` (reused).
    scratch: Vec<Vec<f32>>,
}

/// One camera's share of a [`Preprocessor::fill`].
struct Job<'a> {
    plan: &'a Plan,
    input: &'a CameraInput,
    frame: &'a CameraFrame,
    out: &'a mut [f32],
}

impl Job<'_> {
    fn run(self, scratch: &mut Vec<f32>) {
        resample(
            self.plan,
            self.input,
            &self.frame.pixels,
            self.frame.format,
            self.frame.width_px as usize,
            scratch,
            self.out,
        );
    }
}

impl Preprocessor {
    /// For the cameras of a manifest, in its order, on the calling thread only.
    pub fn new(inputs: &[CameraInput]) -> Preprocessor {
        Preprocessor::with_threads(inputs, 1)
    }

    /// For the cameras of a manifest, sharing them out among `threads` threads (the
    /// calling one included; at least 1, at most one per camera).
    pub fn with_threads(inputs: &[CameraInput], threads: usize) -> Preprocessor {
        Preprocessor {
            inputs: inputs.to_vec(),
            plans: vec![None; inputs.len()],
            scratch: vec![Vec::new(); threads.clamp(1, inputs.len().max(1))],
        }
    }

    /// Threads a fill uses.
    pub fn threads(&self) -> usize {
        self.scratch.len()
    }

    /// Numbers in the whole tensor.
    pub fn len(&self) -> usize {
        self.inputs
            .iter()
            .map(|c| 3 * c.width as usize * c.height as usize)
            .sum()
    }

    /// Whether it takes no camera at all.
    pub fn is_empty(&self) -> bool {
        self.inputs.is_empty()
    }

    /// Writes `frames` (one per input, in the manifest's order) into `out`, the
    /// `[1, N, 3, H, W]` tensor.
    pub fn fill(
        &mut self,
        frames: &[Option<&CameraFrame>],
        out: &mut [f32],
    ) -> Result<(), PreprocessError> {
        if out.len() != self.len() {
            return Err(PreprocessError::Output {
                expected: self.len(),
                found: out.len(),
            });
        }
        // Check every frame and plan its taps before any work is shared out.
        let mut checked = Vec::with_capacity(self.inputs.len());
        for (index, input) in self.inputs.iter().enumerate() {
            let Some(frame) = frames.get(index).copied().flatten() else {
                return Err(PreprocessError::Missing {
                    feature: input.feature.clone(),
                    index,
                });
            };
            let bpp = frame.format.bytes_per_pixel();
            let (w, h) = (frame.width_px as usize, frame.height_px as usize);
            if w == 0 || h == 0 || frame.pixels.len() != w * h * bpp {
                return Err(PreprocessError::BadFrame {
                    feature: input.feature.clone(),
                    width: frame.width_px,
                    height: frame.height_px,
                    bytes: frame.pixels.len(),
                });
            }
            let native = (frame.width_px, frame.height_px);
            if self.plans[index]
                .as_ref()
                .is_none_or(|p| p.native != native)
            {
                self.plans[index] = Some(Plan::new(input, native.0, native.1));
            }
            checked.push(frame);
        }
        let Preprocessor {
            inputs,
            plans,
            scratch,
        } = self;
        let mut jobs = Vec::with_capacity(inputs.len());
        let mut rest = out;
        for ((input, plan), frame) in inputs.iter().zip(plans.iter()).zip(checked) {
            let size = 3 * input.width as usize * input.height as usize;
            let (block, tail) = rest.split_at_mut(size);
            rest = tail;
            if let Some(plan) = plan {
                jobs.push(Job {
                    plan,
                    input,
                    frame,
                    out: block,
                });
            }
        }
        if scratch.len() <= 1 {
            if let Some(first) = scratch.first_mut() {
                for job in jobs {
                    job.run(first);
                }
            }
            return Ok(());
        }
        // Largest frames first; each worker takes the next camera left, so a worker that
        // cannot start leaves its share to the others (the calling thread always works).
        jobs.sort_by_key(|j| j.frame.pixels.len());
        let queue = std::sync::Mutex::new(jobs);
        let next = || {
            queue
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner)
                .pop()
        };
        let (own, others) = scratch.split_at_mut(1);
        std::thread::scope(|s| {
            for (i, scratch) in others.iter_mut().enumerate() {
                let work = || {
                    while let Some(job) = next() {
                        job.run(scratch);
                    }
                };
                // Not started: the calling thread does its share.
                let _started = std::thread::Builder::new()
                    .name(format!("srt-preprocess-{}", i + 1))
                    .spawn_scoped(s, work);
            }
            while let Some(job) = next() {
                job.run(&mut own[0]);
            }
        });
        Ok(())
    }
}

/// Resizes one frame into its `3 × H × W` block of the tensor: columns first (per row, into
/// `scratch`), then rows; then `(v / 255 - mean) / std`.
fn resample(
    plan: &Plan,
    input: &CameraInput,
    pixels: &[u8],
    format: PixelFormat,
    native_w: usize,
    scratch: &mut Vec<f32>,
    out: &mut [f32],
) {
    let bpp = format.bytes_per_pixel();
    let (out_w, out_h) = (input.width as usize, input.height as usize);
    // Only the rows the row taps read.
    let first_row = plan.rows.start.first().copied().unwrap_or(0);
    let last_row = plan
        .rows
        .start
        .iter()
        .zip(&plan.rows.len)
        .map(|(s, n)| s + n)
        .max()
        .unwrap_or(0);
    let rows = last_row.saturating_sub(first_row);
    scratch.clear();
    scratch.resize(3 * rows * out_w, 0.0);
    let c = &plan.columns;
    for r in 0..rows {
        let row = &pixels[(first_row + r) * native_w * bpp..(first_row + r + 1) * native_w * bpp];
        for x in 0..out_w {
            let (s, n) = (c.start[x], c.len[x]);
            let w = &c.weights[x * c.stride..x * c.stride + n];
            let mut acc = [0.0f32; 3];
            for (k, wk) in w.iter().enumerate() {
                let p = &row[(s + k) * bpp..(s + k) * bpp + 3];
                acc[0] += wk * f32::from(p[0]);
                acc[1] += wk * f32::from(p[1]);
                acc[2] += wk * f32::from(p[2]);
            }
            for ch in 0..3 {
                scratch[(ch * rows + r) * out_w + x] = acc[ch];
            }
        }
    }
    let t = &plan.rows;
    for ch in 0..3 {
        let scale = 1.0 / (255.0 * input.std[ch]);
        let bias = input.mean[ch] / input.std[ch];
        let plane = &mut out[ch * out_h * out_w..(ch + 1) * out_h * out_w];
        for y in 0..out_h {
            let (s, n) = (t.start[y] - first_row, t.len[y]);
            let w = &t.weights[y * t.stride..y * t.stride + n];
            let dst = &mut plane[y * out_w..(y + 1) * out_w];
            dst.fill(0.0);
            for (k, wk) in w.iter().enumerate() {
                let src = &scratch[(ch * rows + s + k) * out_w..(ch * rows + s + k + 1) * out_w];
                for (d, v) in dst.iter_mut().zip(src) {
                    *d += wk * v;
                }
            }
            for d in dst.iter_mut() {
                *d = *d * scale - bias;
            }
        }
    }
}

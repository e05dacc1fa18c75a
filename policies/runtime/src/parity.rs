//! Parity with PyTorch: `policies/tools/export.py` stores PyTorch's fp32 outputs for a fixed
//! input that both sides can make bit for bit, in the bundle's `parity/`.
//!
//! **A bundle proves itself on the machine it runs on.** The same int8 + bf16 bundle decoded
//! within 0.42 mm of fp32 on an Intel Xeon with AMX and 3.6 mm and 2.0° away on an AMD EPYC
//! without AVX-512: another CPU, another policy. So on load ([`crate::PolicyBundle::load`])
//! the bundle runs its parity input on the engine it will use (ACT: the images; Diffusion
//! Policy: the images and the stored initial noise, through the DDIM loop with the stored
//! step count), de-normalises and decodes its output and the stored one against the
//! identity pose of each arm, and is refused if any target differs by more than the
//! manifest's `[parity]` tolerance (default 0.5 mm and 0.5°, the project's goal for its
//! fastest path; the jaw 0.5°), with the numbers, naming the fp32 bundle (or engine) to
//! use instead. A bundle with no `parity/parity.json` loads unchecked, and says so, only if
//! nothing is in doubt: an fp32 bundle (neither derived nor made for an engine) on the CPU
//! provider. Any other bundle without parity data is refused.
//!
//! A Diffusion Policy bundle is checked at the DDIM step count its parity data stores (the
//! exporter's 10), which is not always the count it serves at: the report says both.

use std::path::{Path, PathBuf};
use std::time::Instant;

use srt_core::frames::{ArmId, Bimanual, Pose};

use crate::bundle::{InferenceError, PolicyBundle};
use crate::error::BundleError;
use crate::manifest::{ParitySpec, PolicyKind};

/// The directory in a bundle with the parity data.
pub const PARITY_DIR: &str = "parity";

/// Its index: the input shape, the tensors' files (and Diffusion Policy's DDIM steps).
pub const PARITY_INDEX: &str = "parity.json";

/// What the check on load found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ParityReport {
    /// Largest position difference of a decoded target from the stored outputs', mm.
    pub position_mm: f64,
    /// Largest rotation difference, degrees.
    pub rotation_deg: f64,
    /// Largest jaw angle difference, degrees.
    pub jaw_deg: f64,
    /// Diffusion Policy: the DDIM steps the check ran.
    pub ddim_steps: Option<u32>,
    /// Largest output difference over the stored outputs' RMS.
    pub relative: f64,
    /// The tolerance it was held to.
    pub tolerance: ParitySpec,
    /// How long the check took (its share of the load), seconds.
    pub duration_s: f64,
}

impl ParityReport {
    /// One line for the operator.
    pub fn describe(&self) -> String {
        let steps = self
            .ddim_steps
            .map(|n| format!(" at {n} DDIM steps"))
            .unwrap_or_default();
        format!(
            "{:.4} mm, {:.4}°, jaw {:.4}° from the stored fp32 outputs ({:.2} % of their RMS; tolerance {} mm, {}°, jaw {}°), checked on load{steps} in {:.0} ms",
            self.position_mm,
            self.rotation_deg,
            self.jaw_deg,
            self.relative * 100.0,
            self.tolerance.max_position_mm,
            self.tolerance.max_rotation_deg,
            self.tolerance.max_jaw_deg,
            self.duration_s * 1e3
        )
    }
}

/// The processor's model name (`/proc/cpuinfo`), for refusals: the same bundle on another
/// CPU can be another policy.
pub fn machine() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|text| {
            text.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|m| m.trim().to_owned())
        })
        .unwrap_or_else(|| "this machine's processor".to_owned())
}

/// What a refused bundle's user should load instead.
fn instead(bundle: &PolicyBundle) -> String {
    let from = &bundle.manifest().provenance.derived_from;
    if from.is_empty() {
        // It is the fp32 bundle itself: what is left to change is the engine.
        return if bundle.engine().provider == crate::runtime::Provider::Cpu {
            "it is itself an fp32 bundle on the fp32 CPU engine: re-export it from its checkpoint (policies/tools/export.py)".to_owned()
        } else {
            "run it on ONNX Runtime's fp32 CPU engine instead ([policies] provider = \"cpu\")"
                .to_owned()
        };
    }
    let sibling = bundle.dir().parent().map(|p| p.join(from));
    match sibling {
        Some(s) if s.join(crate::manifest::MANIFEST_FILE).is_file() => format!(
            "use the fp32 bundle it was derived from, `{from}` ({})",
            s.display()
        ),
        _ => format!("use the fp32 bundle it was derived from, `{from}`"),
    }
}

/// Largest position (mm), rotation (degrees) and jaw angle (degrees) difference of two
/// decoded chunks, over every step and both arms. NaN propagates (it never passes a check).
pub fn decoded_difference(
    a: &[srt_core::frames::BimanualTarget],
    b: &[srt_core::frames::BimanualTarget],
) -> (f64, f64, f64) {
    let worse = |w: f64, v: f64| if v.is_nan() || v > w { v } else { w };
    let mut worst: (f64, f64, f64) = (0.0, 0.0, 0.0);
    for (p, q) in a.iter().zip(b) {
        for arm in ArmId::ALL {
            let (x, y) = (p.get(arm), q.get(arm));
            let (xp, yp) = (x.camera_from_tool, y.camera_from_tool);
            let mm = (xp.translation.vector - yp.translation.vector).norm() * 1000.0;
            let deg = xp.rotation.angle_to(&yp.rotation).to_degrees();
            let jaw_deg = (x.jaw_rad - y.jaw_rad).abs().to_degrees();
            worst = (
                worse(worst.0, mm),
                worse(worst.1, deg),
                worse(worst.2, jaw_deg),
            );
        }
    }
    worst
}

/// Why a bundle without parity data may not load unchecked, or `None` if it may.
fn must_prove_itself(bundle: &PolicyBundle) -> Option<String> {
    let m = bundle.manifest();
    if !m.provenance.derived_from.is_empty() {
        return Some(format!(
            "it is derived from `{}`",
            m.provenance.derived_from
        ));
    }
    if let Some(p) = m.runtime.provider {
        return Some(format!("it was made for {}", p.label()));
    }
    let engine = bundle.engine().provider;
    (engine != crate::runtime::Provider::Cpu).then(|| {
        format!(
            "it would run on {}, not the fp32 CPU reference",
            engine.label()
        )
    })
}

/// Largest difference over `reference`'s RMS.
fn relative_difference(out: &[f32], reference: &[f32]) -> f64 {
    let rms = (reference.iter().map(|v| f64::from(*v).powi(2)).sum::<f64>()
        / reference.len().max(1) as f64)
        .sqrt();
    let worst = out
        .iter()
        .zip(reference)
        .map(|(a, b)| f64::from((a - b).abs()))
        .fold(0.0, f64::max);
    worst / rms.max(f64::MIN_POSITIVE)
}

/// The check on load (see the module docs): `Ok(None)` if the bundle stores no parity data.
pub(crate) fn check(bundle: &mut PolicyBundle) -> Result<Option<ParityReport>, BundleError> {
    let dir = bundle.dir().join(PARITY_DIR);
    let index_path = dir.join(PARITY_INDEX);
    if !index_path.is_file() {
        return match must_prove_itself(bundle) {
            None => Ok(None),
            Some(why) => Err(BundleError::Unproven {
                dir: bundle.dir().to_path_buf(),
                engine: bundle.engine().provider.label().to_owned(),
                why,
            }),
        };
    }
    let started = Instant::now();
    let text = std::fs::read_to_string(&index_path).map_err(|source| BundleError::Io {
        path: index_path.clone(),
        source,
    })?;
    let index: serde_json::Value = serde_json::from_str(&text).map_err(|e| BundleError::Parse {
        path: index_path.clone(),
        message: e.to_string(),
    })?;
    let file_of = |name: &str| -> Result<PathBuf, BundleError> {
        index["tensors"][name]["file"]
            .as_str()
            .map(|f| dir.join(f))
            .ok_or_else(|| {
                BundleError::field(
                    &index_path,
                    format!("tensors.{name}.file"),
                    "the file of the stored tensor",
                    "none",
                )
            })
    };
    let read = |name: &str| -> Result<(PathBuf, Vec<f32>), BundleError> {
        let path = file_of(name)?;
        let data = read_f32_file(&path).map_err(|source| BundleError::Io {
            path: path.clone(),
            source,
        })?;
        Ok((path, data))
    };
    let images = parity_input(bundle.image_len());
    let mut checked_steps = None;
    let ((reference_path, reference), out) = match bundle.manifest().kind {
        PolicyKind::Act => (read("actions")?, bundle.infer_normalized(&images, &[])),
        PolicyKind::Diffusion => {
            let (noise_path, noise) = read("noise_in")?;
            let steps = index["ddim_steps"]
                .as_u64()
                .and_then(|s| u32::try_from(s).ok())
                .ok_or_else(|| {
                    BundleError::field(
                        &index_path,
                        "ddim_steps",
                        "the DDIM steps of the stored chunk",
                        "none",
                    )
                })?;
            let chunk_len =
                bundle.manifest().action.chunk_size * srt_core::representation::ACTION_DIM;
            if noise.len() != chunk_len {
                return Err(BundleError::field(
                    &noise_path,
                    "numbers",
                    format!("{chunk_len} (chunk × 20)"),
                    noise.len(),
                ));
            }
            let saved = bundle.ddim_steps();
            checked_steps = Some(steps);
            bundle.set_ddim_steps(steps);
            let out = bundle.infer_normalized(&images, &noise);
            bundle.set_ddim_steps(saved);
            (read("chunk")?, out)
        }
    };
    let engine = bundle.engine().provider.label().to_owned();
    let failed = |message: String| BundleError::ParityFailed {
        dir: bundle.dir().to_path_buf(),
        engine: engine.clone(),
        message,
        instead: instead(bundle),
    };
    let out = match out {
        Ok(out) => out,
        Err(InferenceError::Graph(e)) => return Err(e),
        Err(e) => return Err(failed(format!("gave no usable chunk: {e}"))),
    };
    if reference.len() != out.len() {
        return Err(BundleError::field(
            &reference_path,
            "numbers",
            format!("{} (the chunk the graph gives)", out.len()),
            reference.len(),
        ));
    }
    let anchor = Bimanual::new(Pose::identity(), Pose::identity());
    let (mut got, mut want) = (Vec::new(), Vec::new());
    bundle.decode(&reference, &anchor, &mut want).map_err(|e| {
        BundleError::field(
            &reference_path,
            "numbers",
            "a chunk that decodes into poses",
            e,
        )
    })?;
    bundle
        .decode(&out, &anchor, &mut got)
        .map_err(|e| failed(format!("gave a chunk that does not decode: {e}")))?;
    let (position_mm, rotation_deg, jaw_deg) = decoded_difference(&got, &want);
    let relative = relative_difference(&out, &reference);
    let tolerance = bundle.manifest().parity;
    // NaN never passes.
    if !(position_mm <= tolerance.max_position_mm
        && rotation_deg <= tolerance.max_rotation_deg
        && jaw_deg <= tolerance.max_jaw_deg)
    {
        return Err(BundleError::Deviates(Box::new(crate::error::Deviation {
            dir: bundle.dir().to_path_buf(),
            engine,
            machine: machine(),
            position_mm,
            rotation_deg,
            jaw_deg,
            relative_pct: relative * 100.0,
            max_position_mm: tolerance.max_position_mm,
            max_rotation_deg: tolerance.max_rotation_deg,
            max_jaw_deg: tolerance.max_jaw_deg,
            instead: instead(bundle),
        })));
    }
    Ok(Some(ParityReport {
        position_mm,
        rotation_deg,
        jaw_deg,
        ddim_steps: checked_steps,
        relative,
        tolerance,
        duration_s: started.elapsed().as_secs_f64(),
    }))
}

/// `export.py`'s `parity_input`: `x[i] = ((i · 2654435761) mod 2³²) / 2³² · 4 − 2`, as f32.
pub fn parity_input(len: usize) -> Vec<f32> {
    (0..len as u64)
        .map(|i| {
            ((i.wrapping_mul(2_654_435_761) % (1 << 32)) as f64 / 4_294_967_296.0 * 4.0 - 2.0)
                as f32
        })
        .collect()
}

/// A file of little-endian f32 numbers, as `export.py` writes them.
pub fn read_f32_file(path: &Path) -> std::io::Result<Vec<f32>> {
    Ok(std::fs::read(path)?
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_input_formula_is_export_py_s() {
        let x = parity_input(3);
        // i = 1: 2654435761 / 2^32 · 4 − 2.
        assert!((x[0] + 2.0).abs() < 1e-7);
        assert!((f64::from(x[1]) - (2_654_435_761.0 / 4_294_967_296.0 * 4.0 - 2.0)).abs() < 1e-6);
    }
}

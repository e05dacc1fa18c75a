//! A loaded policy bundle: its manifest, its graphs in ONNX Runtime (checked against the
//! manifest), and the path from a query's images to decoded robot targets.

use std::path::{Path, PathBuf};

use srt_core::frames::{Bimanual, BimanualTarget, Pose};
use srt_core::normalization::ActionStats;
use srt_core::representation::{ACTION_DIM, ActionVector, DecodeError, decode_chunk_into};
use thiserror::Error;

use crate::ddim::Ddim;
use crate::error::BundleError;
use crate::manifest::{Manifest, PolicyKind};
use crate::parity::ParityReport;
use crate::runtime::{Engine, RuntimeOptions, choose_engine, ensure_loaded, provider_available};
use crate::session::Graph;

/// The graphs of a loaded bundle.
#[derive(Debug)]
enum Graphs {
    Act(Graph),
    Diffusion(Box<DiffusionGraphs>),
}

/// Diffusion Policy's two graphs and its scheduler.
#[derive(Debug)]
struct DiffusionGraphs {
    encoder: Graph,
    noise_predictor: Graph,
    ddim: Ddim,
    /// The encoder's output of the current query, kept to reuse its allocation.
    global_cond: Vec<f32>,
}

/// A bundle ready to run: everything in it was checked at load time.
#[derive(Debug)]
pub struct PolicyBundle {
    dir: PathBuf,
    manifest: Manifest,
    stats: ActionStats,
    graphs: Graphs,
    /// DDIM steps per query (Diffusion Policy).
    ddim_steps: u32,
    /// The engine its graphs run on, and why that one.
    engine: Engine,
    /// Its check on load against its stored outputs (`None`: it stores none).
    parity: Option<ParityReport>,
}

/// A query that produced no usable chunk.
#[derive(Debug, Error)]
pub enum InferenceError {
    /// The images were not what the bundle takes.
    #[error("the policy takes {expected} input numbers ({what}), got {found}")]
    Input {
        /// What it takes.
        what: String,
        /// How many numbers it takes.
        expected: usize,
        /// How many it got.
        found: usize,
    },
    /// ONNX Runtime failed.
    #[error(transparent)]
    Graph(#[from] BundleError),
    /// The network's output is not a chunk of finite numbers.
    #[error(
        "the policy's output at step {step}, entry {entry} is {value}: not a number the robot can be sent"
    )]
    NonFinite {
        /// Chunk step.
        step: usize,
        /// Entry of the 20.
        entry: usize,
        /// The value.
        value: f32,
    },
    /// The chunk did not decode into poses.
    #[error(transparent)]
    Decode(#[from] DecodeError),
}

impl PolicyBundle {
    /// Loads the bundle in `dir`: the manifest, then each graph, checked against it, on the
    /// engine [`choose_engine`] picks; then, unless `options.check_parity` is off, runs the
    /// bundle's parity input on that engine and refuses it if its outputs deviate from the
    /// stored ones beyond the manifest's `[parity]` tolerance ([`crate::parity`]).
    pub fn load(dir: &Path, options: &RuntimeOptions) -> Result<PolicyBundle, BundleError> {
        let manifest = Manifest::load(dir)?;
        // The console's provider chooses the process's library, never a bundle's
        // preference, so which engine a bundle gets does not depend on the load order.
        let loaded = ensure_loaded(options.library.as_deref(), options.provider)?;
        let engine = choose_engine(options, manifest.runtime.provider, &loaded, |p| {
            provider_available(p).unwrap_or(false)
        });
        let effective = RuntimeOptions {
            provider: engine.provider,
            ..options.clone()
        };
        let check_parity = options.check_parity;
        let options = &effective;
        let manifest_path = dir.join(crate::manifest::MANIFEST_FILE);
        let stats = manifest.action_stats().ok_or_else(|| {
            BundleError::field(&manifest_path, "stats", "20 entries each", "other lengths")
        })?;
        let missing =
            |field: &str| BundleError::field(&manifest_path, field, "a graph table", "none");
        let g = &manifest.graphs;
        let (graphs, ddim_steps) = match manifest.kind {
            PolicyKind::Act => {
                let spec = g.act.as_ref().ok_or_else(|| missing("graphs.act"))?;
                (Graphs::Act(Graph::load(dir, spec, options)?), 0)
            }
            PolicyKind::Diffusion => {
                let encoder = g
                    .encoder
                    .as_ref()
                    .ok_or_else(|| missing("graphs.encoder"))?;
                let noise = g
                    .noise_predictor
                    .as_ref()
                    .ok_or_else(|| missing("graphs.noise_predictor"))?;
                let scheduler = manifest.scheduler.ok_or_else(|| missing("scheduler"))?;
                (
                    Graphs::Diffusion(Box::new(DiffusionGraphs {
                        encoder: Graph::load(dir, encoder, options)?,
                        noise_predictor: Graph::load(dir, noise, options)?,
                        ddim: Ddim::new(&scheduler),
                        global_cond: Vec::new(),
                    })),
                    scheduler.inference_steps,
                )
            }
        };
        let mut bundle = PolicyBundle {
            dir: dir.to_path_buf(),
            manifest,
            stats,
            graphs,
            ddim_steps,
            engine,
            parity: None,
        };
        if check_parity {
            bundle.parity = crate::parity::check(&mut bundle)?;
        }
        Ok(bundle)
    }

    /// The engine its graphs run on, and why that one.
    pub fn engine(&self) -> &Engine {
        &self.engine
    }

    /// Its check on load against its stored outputs: `None` if it stores none (or the check
    /// was turned off).
    pub fn parity(&self) -> Option<&ParityReport> {
        self.parity.as_ref()
    }

    /// The bundle's directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The execution provider its graphs run on.
    pub fn provider(&self) -> crate::runtime::Provider {
        self.engine.provider
    }

    /// Its manifest.
    pub fn manifest(&self) -> &Manifest {
        &self.manifest
    }

    /// Numbers in one query's image tensor: cameras × 3 × height × width.
    pub fn image_len(&self) -> usize {
        let c = &self.manifest.cameras;
        c.len()
            * 3
            * c.first()
                .map_or(0, |c| c.width as usize * c.height as usize)
    }

    /// Sets the DDIM step count per query (Diffusion Policy; clamped to 1 to the training
    /// steps). The manifest's `scheduler.inference_steps` is the default.
    pub fn set_ddim_steps(&mut self, steps: u32) {
        if let Graphs::Diffusion(d) = &self.graphs {
            let max = d.ddim.timesteps(u32::MAX).len() as u32;
            self.ddim_steps = steps.clamp(1, max.max(1));
        }
    }

    /// DDIM steps per query (0 for ACT).
    pub fn ddim_steps(&self) -> u32 {
        self.ddim_steps
    }

    /// The Diffusion Policy observation encoder's output for `images` (for tests and
    /// benchmarks); `None` for ACT.
    pub fn encode(&mut self, images: &[f32]) -> Result<Option<Vec<f32>>, InferenceError> {
        self.check_images(images)?;
        match &mut self.graphs {
            Graphs::Act(_) => Ok(None),
            Graphs::Diffusion(d) => {
                let mut cond = Vec::new();
                d.encoder
                    .run_f32_into(&[("images", images)], &[], "global_cond", &mut cond)?;
                Ok(Some(cond))
            }
        }
    }

    /// One noise prediction at timestep `t` (Diffusion Policy; `None` for ACT).
    pub fn predict_noise(
        &mut self,
        sample: &[f32],
        t: i64,
        global_cond: &[f32],
    ) -> Result<Option<Vec<f32>>, InferenceError> {
        match &mut self.graphs {
            Graphs::Act(_) => Ok(None),
            Graphs::Diffusion(d) => {
                let mut noise = Vec::new();
                d.noise_predictor.run_f32_into(
                    &[("sample", sample), ("global_cond", global_cond)],
                    &[("timestep", &[t])],
                    "noise",
                    &mut noise,
                )?;
                Ok(Some(noise))
            }
        }
    }

    fn check_images(&self, images: &[f32]) -> Result<(), InferenceError> {
        if images.len() != self.image_len() {
            let c = &self.manifest.cameras;
            return Err(InferenceError::Input {
                what: format!(
                    "{} cameras × 3 × {} × {}",
                    c.len(),
                    c.first().map_or(0, |c| c.height),
                    c.first().map_or(0, |c| c.width)
                ),
                expected: self.image_len(),
                found: images.len(),
            });
        }
        Ok(())
    }

    /// The normalised chunk for one query (`chunk_size × 20` numbers). `images` is the
    /// preprocessed NCHW tensor of every camera in the manifest's order; `noise` is Diffusion
    /// Policy's initial sample (`chunk_size × 20` standard normal numbers; ignored by ACT).
    pub fn infer_normalized(
        &mut self,
        images: &[f32],
        noise: &[f32],
    ) -> Result<Vec<f32>, InferenceError> {
        let mut out = Vec::new();
        self.infer_normalized_into(images, noise, &mut out)?;
        Ok(out)
    }

    /// [`PolicyBundle::infer_normalized`] into `out` (cleared first), reusing its
    /// allocation: the console's inference thread keeps one chunk buffer for every query.
    pub fn infer_normalized_into(
        &mut self,
        images: &[f32],
        noise: &[f32],
        out: &mut Vec<f32>,
    ) -> Result<(), InferenceError> {
        self.check_images(images)?;
        let steps = self.ddim_steps;
        let chunk_len = self.manifest.action.chunk_size * ACTION_DIM;
        match &mut self.graphs {
            Graphs::Act(graph) => graph.run_f32_into(&[("images", images)], &[], "actions", out)?,
            Graphs::Diffusion(d) => {
                let DiffusionGraphs {
                    encoder,
                    noise_predictor,
                    ddim,
                    global_cond,
                } = d.as_mut();
                if noise.len() != chunk_len {
                    return Err(InferenceError::Input {
                        what: "the initial noise, chunk × 20".into(),
                        expected: chunk_len,
                        found: noise.len(),
                    });
                }
                encoder.run_f32_into(&[("images", images)], &[], "global_cond", global_cond)?;
                out.clear();
                out.extend_from_slice(noise);
                ddim.denoise(out, steps, |x, t, prediction| {
                    noise_predictor.run_f32_into(
                        &[("sample", x), ("global_cond", global_cond)],
                        &[("timestep", &[t])],
                        "noise",
                        prediction,
                    )
                })?;
            }
        }
        if let Some((i, v)) = out.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(InferenceError::NonFinite {
                step: i / ACTION_DIM,
                entry: i % ACTION_DIM,
                value: *v,
            });
        }
        Ok(())
    }

    /// A normalised chunk de-normalised with the bundle's statistics and decoded against
    /// `anchor` (the poses measured when the images were captured) into `out` (cleared
    /// first).
    pub fn decode(
        &self,
        normalized: &[f32],
        anchor: &Bimanual<Pose>,
        out: &mut Vec<BimanualTarget>,
    ) -> Result<(), InferenceError> {
        let mut encoded: Vec<ActionVector> = Vec::with_capacity(normalized.len() / ACTION_DIM);
        for (step, row) in normalized.chunks_exact(ACTION_DIM).enumerate() {
            let mut v = [0.0; ACTION_DIM];
            for (entry, (dst, src)) in v.iter_mut().zip(row).enumerate() {
                if !src.is_finite() {
                    return Err(InferenceError::NonFinite {
                        step,
                        entry,
                        value: *src,
                    });
                }
                *dst = f64::from(*src);
            }
            encoded.push(self.stats.denormalize(&v));
        }
        decode_chunk_into(self.manifest.action.representation, anchor, &encoded, out)?;
        Ok(())
    }
}

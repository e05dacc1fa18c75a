//! DDIM (Song et al.), deterministic (η = 0), as diffusers' `DDIMScheduler` with "leading"
//! timestep spacing and no offset: Diffusion Policy's denoising loop, run in the console
//! around the bundle's noise predictor. `policies/tools/srt_models.py` holds the Python
//! reference it is checked against.

use crate::manifest::{BetaSchedule, Prediction, SchedulerSpec};

/// The noise schedule and the DDIM update.
#[derive(Debug, Clone, PartialEq)]
pub struct Ddim {
    spec: SchedulerSpec,
    /// `ᾱ_t` for each training step.
    alphas_cumprod: Vec<f64>,
}

impl Ddim {
    /// The schedule of `spec` (validated by the manifest).
    pub fn new(spec: &SchedulerSpec) -> Ddim {
        let t = spec.train_steps.max(1) as usize;
        let betas: Vec<f64> = match spec.beta_schedule {
            BetaSchedule::Linear => (0..t)
                .map(|i| {
                    let f = if t > 1 {
                        i as f64 / (t - 1) as f64
                    } else {
                        0.0
                    };
                    spec.beta_start + (spec.beta_end - spec.beta_start) * f
                })
                .collect(),
            BetaSchedule::SquaredcosCapV2 => {
                let alpha_bar = |s: f64| {
                    ((s + 0.008) / 1.008 * std::f64::consts::FRAC_PI_2)
                        .cos()
                        .powi(2)
                };
                (0..t)
                    .map(|i| {
                        let (a, b) = (i as f64 / t as f64, (i + 1) as f64 / t as f64);
                        (1.0 - alpha_bar(b) / alpha_bar(a)).min(0.999)
                    })
                    .collect()
            }
        };
        let mut acc = 1.0;
        let alphas_cumprod = betas
            .iter()
            .map(|b| {
                acc *= 1.0 - b;
                acc
            })
            .collect();
        Ddim {
            spec: *spec,
            alphas_cumprod,
        }
    }

    /// The timesteps of an `n`-step denoising, first (noisiest) to last.
    pub fn timesteps(&self, n: u32) -> Vec<i64> {
        let n = n.clamp(1, self.spec.train_steps);
        let ratio = i64::from(self.spec.train_steps / n);
        (0..i64::from(n)).rev().map(|i| i * ratio).collect()
    }

    /// One update: from `sample` at timestep `t`, given the network's `output`, to the
    /// sample at the previous timestep of an `n`-step denoising (in place).
    pub fn step(&self, output: &[f32], t: i64, sample: &mut [f32], n: u32) {
        let n = n.clamp(1, self.spec.train_steps);
        let prev = t - i64::from(self.spec.train_steps / n);
        let at =
            |i: i64| self.alphas_cumprod[i.clamp(0, self.alphas_cumprod.len() as i64 - 1) as usize];
        let a_t = at(t);
        let a_prev = if prev >= 0 {
            at(prev)
        } else if self.spec.set_alpha_to_one {
            1.0
        } else {
            self.alphas_cumprod[0]
        };
        let (sa_t, sb_t) = (a_t.sqrt(), (1.0 - a_t).sqrt());
        let (sa_prev, sb_prev) = (a_prev.sqrt(), (1.0 - a_prev).sqrt());
        let r = self.spec.clip_range;
        for (x, &o) in sample.iter_mut().zip(output) {
            let (xf, of) = (f64::from(*x), f64::from(o));
            let (mut x0, eps) = match self.spec.prediction {
                Prediction::Epsilon => ((xf - sb_t * of) / sa_t, of),
                Prediction::Sample => (of, (xf - sa_t * of) / sb_t),
            };
            if self.spec.clip_sample {
                x0 = x0.clamp(-r, r);
            }
            *x = (sa_prev * x0 + sb_prev * eps) as f32;
        }
    }

    /// Denoises `sample` (initial noise, in place) in `n` steps; `predict` is the noise
    /// predictor, called with the current sample and timestep, writing its output.
    pub fn denoise<E>(
        &self,
        sample: &mut [f32],
        n: u32,
        mut predict: impl FnMut(&[f32], i64, &mut Vec<f32>) -> Result<(), E>,
    ) -> Result<(), E> {
        let mut output = Vec::with_capacity(sample.len());
        for t in self.timesteps(n) {
            predict(sample, t, &mut output)?;
            self.step(&output, t, sample, n);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(prediction: Prediction) -> SchedulerSpec {
        SchedulerSpec {
            train_steps: 100,
            inference_steps: 100,
            beta_schedule: BetaSchedule::SquaredcosCapV2,
            beta_start: 1e-4,
            beta_end: 0.02,
            prediction,
            clip_sample: false,
            clip_range: 1.0,
            set_alpha_to_one: true,
        }
    }

    #[test]
    fn timesteps_are_leading_and_descending() {
        let d = Ddim::new(&spec(Prediction::Epsilon));
        assert_eq!(d.timesteps(10), vec![90, 80, 70, 60, 50, 40, 30, 20, 10, 0]);
        assert_eq!(d.timesteps(100).len(), 100);
        assert_eq!(d.timesteps(100)[0], 99);
    }

    #[test]
    fn the_schedule_decreases_from_nearly_one() {
        let d = Ddim::new(&spec(Prediction::Epsilon));
        assert!(d.alphas_cumprod[0] > 0.99);
        assert!(d.alphas_cumprod.windows(2).all(|w| w[1] < w[0]));
        assert!(*d.alphas_cumprod.last().unwrap_or(&1.0) < 0.01);
    }

    /// With the true noise as the prediction, DDIM recovers the clean sample exactly: from
    /// `x_t = √ᾱ x0 + √(1-ᾱ) ε`, one step to the end gives `x0`.
    #[test]
    fn a_perfect_noise_prediction_recovers_the_sample() {
        let d = Ddim::new(&spec(Prediction::Epsilon));
        let x0 = [0.3f32, -0.7, 0.1];
        let eps = [1.2f32, -0.4, 0.9];
        let t = 50;
        // x_t = √ᾱ x0 + √(1-ᾱ) ε.
        let noised = |d: &Ddim| -> Vec<f32> {
            let a = d.alphas_cumprod[t as usize];
            x0.iter()
                .zip(&eps)
                .map(|(x, e)| (a.sqrt() * f64::from(*x) + (1.0 - a).sqrt() * f64::from(*e)) as f32)
                .collect()
        };
        let mut x = noised(&d);
        d.step(&eps, t, &mut x, 1);
        for (got, want) in x.iter().zip(&x0) {
            assert!((got - want).abs() < 1e-5, "{got} vs {want}");
        }
        // The same through a sample-predicting network.
        let d = Ddim::new(&spec(Prediction::Sample));
        let mut x = noised(&d);
        d.step(&x0, t, &mut x, 1);
        for (got, want) in x.iter().zip(&x0) {
            assert!((got - want).abs() < 1e-5, "{got} vs {want}");
        }
    }
}

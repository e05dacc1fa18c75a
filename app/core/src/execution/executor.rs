use std::collections::VecDeque;
use std::sync::Arc;

use serde::{Deserialize, Serialize};
use thiserror::Error;

use super::ensemble::{ArmAverager, DEFAULT_ENSEMBLE_K, ensemble_weight};
use crate::frames::{ArmId, Bimanual, BimanualTarget};
use crate::time::Timestamp;

/// Which policy made a chunk: a hash of the bundle's content (or of the scripted expert's
/// settings). The gate executes only chunks of the policy it armed, so a chunk from a policy
/// being replaced can never run under the new one's name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct PolicyId(pub u64);

impl PolicyId {
    /// The FNV-1a 64-bit hash of `parts`, in order (each part's length is hashed too, so
    /// `["ab", "c"]` and `["a", "bc"]` differ).
    pub fn of(parts: &[&[u8]]) -> PolicyId {
        const OFFSET: u64 = 0xcbf2_9ce4_8422_2325;
        const PRIME: u64 = 0x0000_0100_0000_01b3;
        let mut h = OFFSET;
        let mut eat = |b: u8| {
            h ^= u64::from(b);
            h = h.wrapping_mul(PRIME);
        };
        for part in parts {
            for b in (part.len() as u64).to_le_bytes() {
                eat(b);
            }
            for &b in *part {
                eat(b);
            }
        }
        PolicyId(h)
    }
}

impl PolicyId {
    /// The low 32 bits as 8 hex digits, for logs and labels (like a short commit hash).
    pub fn short(self) -> String {
        format!("{:08x}", self.0 & 0xffff_ffff)
    }
}

impl std::fmt::Display for PolicyId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{:016x}", self.0)
    }
}

/// How overlapping chunks become one target stream.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "mode", rename_all = "snake_case")]
pub enum ExecutionMode {
    /// Query every policy step and average all predictions for each step (ACT).
    TemporalEnsembling {
        /// Weight decay `k` in `exp(−k·i)`, `i = 0` the oldest prediction.
        k: f64,
    },
    /// Execute the first `execute_steps` targets of a chunk, then switch to the next chunk.
    RecedingHorizon {
        /// Targets executed from each chunk before the next one takes over.
        execute_steps: usize,
    },
}

impl Default for ExecutionMode {
    fn default() -> Self {
        ExecutionMode::TemporalEnsembling {
            k: DEFAULT_ENSEMBLE_K,
        }
    }
}

/// A chunk decoded to absolute targets, with the times it was made under.
#[derive(Debug, Clone, PartialEq)]
pub struct TimedChunk {
    /// Absolute targets; element `j` is meant for `observed_at + j · step_s`.
    pub targets: Arc<[BimanualTarget]>,
    /// Capture time of the frames the policy saw (the chunk's time origin).
    pub observed_at: Timestamp,
    /// When each arm's anchor pose (the one its part of the chunk was decoded against) was
    /// measured: each arm publishes on its own, so each has its own time.
    pub anchor_measured_at: Bimanual<Timestamp>,
    /// How far apart the frames of the query were captured: newest capture minus oldest,
    /// seconds (0 for a policy that reads one snapshot).
    pub frames_span_s: f64,
    /// The policy that made it.
    pub policy: PolicyId,
    /// When inference finished.
    pub inferred_at: Timestamp,
    /// Policy step period, seconds.
    pub step_s: f64,
    /// Monotonic query number, for logs and overlays.
    pub sequence: u64,
}

/// Why a chunk was not accepted.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ExecutionError {
    /// A chunk with no targets.
    #[error("chunk {sequence} has no targets")]
    EmptyChunk {
        /// The chunk's sequence number.
        sequence: u64,
    },
    /// A step period that is not a positive finite number.
    #[error("chunk {sequence} has step period {step_s} s; it must be positive and finite")]
    BadStep {
        /// The chunk's sequence number.
        sequence: u64,
        /// The offending period.
        step_s: f64,
    },
    /// A chunk whose step period differs from the chunks already queued.
    #[error("chunk {sequence} has step period {step_s} s but the queued chunks use {expected_s} s")]
    StepMismatch {
        /// The chunk's sequence number.
        sequence: u64,
        /// Its period.
        step_s: f64,
        /// The queued chunks' period.
        expected_s: f64,
    },
    /// A chunk observed before the newest queued chunk.
    #[error(
        "chunk {sequence} was observed before the newest queued chunk; chunks must arrive in observation order"
    )]
    OutOfOrder {
        /// The chunk's sequence number.
        sequence: u64,
    },
    /// A chunk observed before the last resume: it predates the current pose.
    #[error(
        "chunk {sequence} was observed before motion last resumed; it is stale and was discarded"
    )]
    ObservedBeforeReset {
        /// The chunk's sequence number.
        sequence: u64,
    },
    /// A bad mode parameter.
    #[error("invalid execution mode: {0}")]
    BadMode(&'static str),
}

/// One servo tick's target and where it came from. Every figure covers EVERY contributing
/// chunk (with ensembling the oldest weighs most), so the gate can check each of them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExecutedTarget {
    /// The target to send (ensembled and/or interpolated).
    pub target: BimanualTarget,
    /// Observation time of the newest chunk that contributed.
    pub newest_observed_at: Timestamp,
    /// Observation time of the oldest chunk that contributed.
    pub oldest_observed_at: Timestamp,
    /// The largest `|anchor measured − observed|` of any contributing chunk and arm, seconds.
    pub max_anchor_skew_s: f64,
    /// The largest frame span (newest capture − oldest) of any contributing chunk, seconds.
    pub max_frames_span_s: f64,
    /// The policy every contributing chunk came from, or `None` if they disagree.
    pub policy: Option<PolicyId>,
    /// Inference finish time of the newest contributing chunk.
    pub newest_inferred_at: Timestamp,
    /// Sequence number of the newest contributing chunk.
    pub newest_sequence: u64,
    /// How many chunks contributed.
    pub contributing_chunks: usize,
}

/// A policy's chunks cannot be executed under the gate's chunk age limit.
#[derive(Debug, Clone, PartialEq, Error)]
#[error("{0}")]
pub struct TimingError(pub String);

/// How a policy's chunks will be executed under the chunk age limit, or why they cannot.
///
/// The gate executes no chunk observed longer ago than `max_chunk_age_s`, and the executor
/// leaves such chunks out of an ensemble. So:
/// - with temporal ensembling the policy is queried every `step_s`, and a chunk contributes
///   until it is `max_chunk_age_s` old or runs out of steps: at most
///   `min(chunk_len, ⌊max_chunk_age_s / step_s⌋)` chunks are averaged, and a new chunk must
///   arrive (`step_s` plus the query latency after the last) before the newest expires;
/// - with a receding horizon of `n` steps a chunk is executed until `n · step_s` after its
///   observation, plus the next query's latency, all of which must be within the limit.
///
/// Returns the number of chunks an ensemble averages (1 for a receding horizon).
pub fn check_timing(
    mode: ExecutionMode,
    step_s: f64,
    chunk_len: usize,
    max_chunk_age_s: f64,
    latency_s: f64,
) -> Result<usize, TimingError> {
    if !(step_s.is_finite() && step_s > 0.0) || chunk_len == 0 {
        return Err(TimingError(format!(
            "a chunk of {chunk_len} steps of {step_s} s cannot be executed"
        )));
    }
    let latency_s = if latency_s.is_finite() {
        latency_s.max(0.0)
    } else {
        0.0
    };
    let ms = |s: f64| s * 1e3;
    match mode {
        ExecutionMode::TemporalEnsembling { .. } => {
            let newest_oldest_s = step_s + latency_s;
            if newest_oldest_s > max_chunk_age_s {
                return Err(TimingError(format!(
                    "temporal ensembling queries every {:.0} ms; with {:.0} ms of inference the \
                     newest chunk is up to {:.0} ms old when the next arrives, over the \
                     {:.0} ms chunk age limit (safety.max_chunk_age_s): the robot would hold \
                     between chunks. Raise the limit or use a faster policy",
                    ms(step_s),
                    ms(latency_s),
                    ms(newest_oldest_s),
                    ms(max_chunk_age_s)
                )));
            }
            let by_age = (max_chunk_age_s / step_s).floor() as usize;
            Ok(by_age.clamp(1, chunk_len))
        }
        ExecutionMode::RecedingHorizon { execute_steps } => {
            if execute_steps > chunk_len {
                return Err(TimingError(format!(
                    "a receding horizon of {execute_steps} steps is longer than the \
                     {chunk_len}-step chunk"
                )));
            }
            let oldest_s = execute_steps as f64 * step_s + latency_s;
            if oldest_s > max_chunk_age_s {
                return Err(TimingError(format!(
                    "a receding horizon of {execute_steps} steps of {:.0} ms executes each \
                     chunk until it is {:.0} ms old (with {:.0} ms of inference), over the \
                     {:.0} ms chunk age limit (safety.max_chunk_age_s). Execute at most {} \
                     steps, or raise the limit",
                    ms(step_s),
                    ms(oldest_s),
                    ms(latency_s),
                    ms(max_chunk_age_s),
                    ((max_chunk_age_s - latency_s) / step_s).floor().max(0.0)
                )));
            }
            Ok(1)
        }
    }
}

/// Chunks older than this many chunk lengths are dropped even if a clock jump kept them.
const MAX_QUEUED_CHUNKS: usize = 256;

/// Turns decoded chunks into a target for any servo time.
#[derive(Debug, Clone)]
pub struct ChunkExecutor {
    mode: ExecutionMode,
    /// Oldest first. Ensembling keeps every chunk that still covers the present; receding
    /// horizon keeps the executing chunk at the front and at most one pending behind it.
    chunks: VecDeque<TimedChunk>,
    /// Chunks observed before this are refused (set by [`ChunkExecutor::reset_since`]), so a
    /// query that was in flight during a resume can never contribute.
    observed_floor: Timestamp,
    /// Origin of the ensembling grid: the first chunk's observation time since the last reset.
    /// Fixed until the next reset so step indices never shift under a running ensemble.
    epoch: Option<Timestamp>,
    /// Chunks observed longer ago than this never contribute (the gate's chunk age limit),
    /// seconds; `None`: no limit.
    max_age_s: Option<f64>,
}

/// What the contributing chunks were made under, accumulated over every one of them.
#[derive(Clone, Copy)]
struct Provenance {
    newest: usize,
    oldest_observed_at: Timestamp,
    max_anchor_skew_s: f64,
    max_frames_span_s: f64,
    policy: Option<PolicyId>,
    count: usize,
}

impl Provenance {
    fn of(index: usize, chunk: &TimedChunk) -> Provenance {
        Provenance {
            newest: index,
            oldest_observed_at: chunk.observed_at,
            max_anchor_skew_s: anchor_skew_s(chunk),
            max_frames_span_s: chunk.frames_span_s,
            policy: Some(chunk.policy),
            count: 1,
        }
    }

    /// Both sets of contributors; `other`'s newest is the newest when it is later.
    fn union(self, other: Provenance, chunks: &VecDeque<TimedChunk>) -> Provenance {
        let newest = if chunks[other.newest].observed_at >= chunks[self.newest].observed_at {
            other.newest
        } else {
            self.newest
        };
        Provenance {
            newest,
            oldest_observed_at: self.oldest_observed_at.min(other.oldest_observed_at),
            max_anchor_skew_s: self.max_anchor_skew_s.max(other.max_anchor_skew_s),
            max_frames_span_s: self.max_frames_span_s.max(other.max_frames_span_s),
            policy: if self.policy == other.policy {
                self.policy
            } else {
                None
            },
            count: self.count.max(other.count),
        }
    }
}

/// The larger of the chunk's two arms' `|anchor measured − observed|`, seconds.
fn anchor_skew_s(chunk: &TimedChunk) -> f64 {
    chunk
        .anchor_measured_at
        .iter()
        .map(|(_, t)| t.seconds_since(chunk.observed_at).abs())
        .fold(0.0, f64::max)
}

impl ChunkExecutor {
    /// An executor in `mode`.
    pub fn new(mode: ExecutionMode) -> Result<Self, ExecutionError> {
        match mode {
            ExecutionMode::TemporalEnsembling { k } if !(k.is_finite() && k >= 0.0) => {
                return Err(ExecutionError::BadMode(
                    "ensembling k must be finite and >= 0",
                ));
            }
            ExecutionMode::RecedingHorizon { execute_steps: 0 } => {
                return Err(ExecutionError::BadMode(
                    "receding horizon must execute at least 1 step",
                ));
            }
            _ => {}
        }
        Ok(Self {
            mode,
            // Sized once: pushing a chunk on the control loop never grows it.
            chunks: VecDeque::with_capacity(MAX_QUEUED_CHUNKS + 1),
            observed_floor: Timestamp::ZERO,
            epoch: None,
            max_age_s: None,
        })
    }

    /// Chunks observed longer ago than `max_age_s` are left out of every target from now on
    /// (set it to the gate's chunk age limit: an ensemble must not lean on a chunk the gate
    /// would refuse). Not finite or not positive: no limit.
    pub fn set_max_age_s(&mut self, max_age_s: f64) {
        self.max_age_s = (max_age_s.is_finite() && max_age_s > 0.0).then_some(max_age_s);
    }

    fn expired(&self, chunk: &TimedChunk, now: Timestamp) -> bool {
        self.max_age_s
            .is_some_and(|limit| now.seconds_since(chunk.observed_at) > limit)
    }

    /// The mode in use.
    pub fn mode(&self) -> ExecutionMode {
        self.mode
    }

    /// Discards every chunk, so the next target can only come from a chunk pushed after
    /// this call. Called on resume, so the robot never jumps to where it would have been.
    pub fn reset(&mut self) {
        self.chunks.clear();
        self.epoch = None;
    }

    /// [`Self::reset`], and refuses from now on any chunk observed before `since`: an
    /// inference that was already running when motion resumed delivers a stale chunk.
    pub fn reset_since(&mut self, since: Timestamp) {
        self.reset();
        self.observed_floor = self.observed_floor.max(since);
    }

    /// Number of chunks held.
    pub fn queued_chunks(&self) -> usize {
        self.chunks.len()
    }

    /// The chunks held, oldest first (for overlays).
    pub fn chunks(&self) -> impl Iterator<Item = &TimedChunk> {
        self.chunks.iter()
    }

    /// Accepts a newly decoded chunk.
    pub fn push(&mut self, chunk: TimedChunk) -> Result<(), ExecutionError> {
        if chunk.targets.is_empty() {
            return Err(ExecutionError::EmptyChunk {
                sequence: chunk.sequence,
            });
        }
        if !(chunk.step_s.is_finite() && chunk.step_s > 0.0) {
            return Err(ExecutionError::BadStep {
                sequence: chunk.sequence,
                step_s: chunk.step_s,
            });
        }
        if chunk.observed_at < self.observed_floor {
            return Err(ExecutionError::ObservedBeforeReset {
                sequence: chunk.sequence,
            });
        }
        if let Some(newest) = self.chunks.back() {
            if (newest.step_s - chunk.step_s).abs() > 1e-12 {
                return Err(ExecutionError::StepMismatch {
                    sequence: chunk.sequence,
                    step_s: chunk.step_s,
                    expected_s: newest.step_s,
                });
            }
            if chunk.observed_at < newest.observed_at {
                return Err(ExecutionError::OutOfOrder {
                    sequence: chunk.sequence,
                });
            }
        }
        if let ExecutionMode::RecedingHorizon { .. } = self.mode {
            // Only the executing chunk and the newest pending one matter.
            while self.chunks.len() >= 2 {
                self.chunks.pop_back();
            }
        }
        self.epoch.get_or_insert(chunk.observed_at);
        self.chunks.push_back(chunk);
        while self.chunks.len() > MAX_QUEUED_CHUNKS {
            self.chunks.pop_front();
        }
        Ok(())
    }

    /// Whether the policy should be queried now: ensembling wants a chunk per policy step,
    /// receding horizon wants the next chunk one step before the current one is used up.
    pub fn wants_query(&self, now: Timestamp) -> bool {
        let Some(newest) = self.chunks.back() else {
            return true;
        };
        let steps_since_newest = now.seconds_since(newest.observed_at) / newest.step_s;
        match self.mode {
            ExecutionMode::TemporalEnsembling { .. } => steps_since_newest >= 1.0 - 1e-9,
            ExecutionMode::RecedingHorizon { execute_steps } => {
                self.chunks.len() < 2 && steps_since_newest + 1.0 >= execute_steps as f64 - 1e-9
            }
        }
    }

    /// The target for servo time `now`, or `None` if no chunk covers it. Drops chunks that
    /// can no longer contribute.
    pub fn target_at(&mut self, now: Timestamp) -> Option<ExecutedTarget> {
        match self.mode {
            ExecutionMode::TemporalEnsembling { k } => self.ensembled_at(now, k),
            ExecutionMode::RecedingHorizon { execute_steps } => {
                self.receding_at(now, execute_steps)
            }
        }
    }

    fn executed(&self, target: BimanualTarget, p: Provenance) -> ExecutedTarget {
        let newest = &self.chunks[p.newest];
        ExecutedTarget {
            target,
            newest_observed_at: newest.observed_at,
            oldest_observed_at: p.oldest_observed_at,
            max_anchor_skew_s: p.max_anchor_skew_s,
            max_frames_span_s: p.max_frames_span_s,
            policy: p.policy,
            newest_inferred_at: newest.inferred_at,
            newest_sequence: newest.sequence,
            contributing_chunks: p.count,
        }
    }

    fn receding_at(&mut self, now: Timestamp, execute_steps: usize) -> Option<ExecutedTarget> {
        // Hand over to the pending chunk once the executing one has run its n steps, or
        // has grown too old to execute.
        if self.chunks.len() >= 2 {
            let current = &self.chunks[0];
            let executed_steps = now.seconds_since(current.observed_at) / current.step_s;
            if executed_steps >= execute_steps as f64 - 1e-9 || self.expired(current, now) {
                self.chunks.pop_front();
            }
        }
        let chunk = self.chunks.front()?;
        if self.expired(chunk, now) {
            return None;
        }
        let u = now.seconds_since(chunk.observed_at) / chunk.step_s;
        let target = sample_chunk(&chunk.targets, u)?;
        Some(self.executed(target, Provenance::of(0, chunk)))
    }

    fn ensembled_at(&mut self, now: Timestamp, k: f64) -> Option<ExecutedTarget> {
        let epoch = self.epoch?;
        let step_s = self.chunks.front()?.step_s;
        let u = now.seconds_since(epoch) / step_s;
        if u < -1e-9 {
            return None;
        }
        let u = u.max(0.0);
        let s0 = u.floor() as i64;
        let alpha = u - s0 as f64;
        // A chunk whose last step is before s0 can never contribute again, nor can one
        // older than the age limit (chunks are held in observation order).
        while let Some(front) = self.chunks.front() {
            let start = self.grid_step(front, epoch, step_s);
            let ended = start + front.targets.len() as i64 - 1 < s0;
            if (ended || self.expired(front, now)) && self.chunks.len() > 1 {
                self.chunks.pop_front();
            } else {
                break;
            }
        }
        let (first, first_prov) = self.ensemble_step(s0, epoch, step_s, k, now)?;
        let (target, prov) = match self.ensemble_step(s0 + 1, epoch, step_s, k, now) {
            Some((second, second_prov)) if alpha > 0.0 => (
                first.interpolate(&second, alpha),
                first_prov.union(second_prov, &self.chunks),
            ),
            _ => (first, first_prov),
        };
        Some(self.executed(target, prov))
    }

    fn grid_step(&self, chunk: &TimedChunk, epoch: Timestamp, step_s: f64) -> i64 {
        (chunk.observed_at.seconds_since(epoch) / step_s).round() as i64
    }

    /// Ensembles every chunk's prediction for grid step `s` (oldest chunk first).
    fn ensemble_step(
        &self,
        s: i64,
        epoch: Timestamp,
        step_s: f64,
        k: f64,
        now: Timestamp,
    ) -> Option<(BimanualTarget, Provenance)> {
        let mut averagers = Bimanual::<ArmAverager>::default();
        let mut prov: Option<Provenance> = None;
        let mut i = 0usize;
        for (index, chunk) in self.chunks.iter().enumerate() {
            let j = s - self.grid_step(chunk, epoch, step_s);
            if j < 0 || j >= chunk.targets.len() as i64 || self.expired(chunk, now) {
                continue;
            }
            let prediction = &chunk.targets[j as usize];
            let w = ensemble_weight(i, k);
            i += 1;
            for arm in ArmId::ALL {
                averagers.get_mut(arm).add(prediction.get(arm), w);
            }
            let this = Provenance::of(index, chunk);
            prov = Some(match prov {
                None => this,
                Some(p) => Provenance {
                    count: p.count + 1,
                    ..p.union(this, &self.chunks)
                },
            });
        }
        let prov = prov?;
        let target = Bimanual::new(averagers.psm1.average()?, averagers.psm2.average()?);
        Some((target, prov))
    }
}

/// The chunk's target at fractional step `u`, interpolated between neighbouring steps; `None`
/// before the chunk starts or after its last step.
fn sample_chunk(targets: &[BimanualTarget], u: f64) -> Option<BimanualTarget> {
    if !(u >= -1e-9) {
        return None;
    }
    let u = u.max(0.0);
    let s0 = u.floor() as usize;
    let last = targets.len().checked_sub(1)?;
    if s0 > last {
        return None;
    }
    if s0 == last {
        return Some(targets[last]);
    }
    Some(targets[s0].interpolate(&targets[s0 + 1], u - s0 as f64))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frames::{ArmTarget, pose_from_parts, rotation_distance_rad};
    use nalgebra::{UnitQuaternion, Vector3};

    fn arm(x: f64, angle: f64, jaw: f64) -> ArmTarget {
        ArmTarget::new(
            pose_from_parts(
                Vector3::new(x, 0.0, 0.1),
                UnitQuaternion::from_axis_angle(&Vector3::y_axis(), angle),
            ),
            jaw,
        )
    }

    fn both(x: f64) -> BimanualTarget {
        Bimanual::new(arm(x, x, x), arm(-x, -x, -x))
    }

    fn chunk(seq: u64, observed_s: f64, step_s: f64, xs: &[f64]) -> TimedChunk {
        let t = Timestamp::from_secs_f64(observed_s);
        TimedChunk {
            targets: xs.iter().map(|&x| both(x)).collect(),
            observed_at: t,
            anchor_measured_at: Bimanual::new(t, t),
            frames_span_s: 0.0,
            policy: PolicyId(7),
            inferred_at: t.add_secs_f64(0.01),
            step_s,
            sequence: seq,
        }
    }

    fn x_of(t: &ExecutedTarget) -> f64 {
        t.target.psm1.camera_from_tool.translation.x
    }

    fn at(s: f64) -> Timestamp {
        Timestamp::from_secs_f64(s)
    }

    #[test]
    fn interpolates_between_policy_steps_at_servo_rate() {
        let mut ex = ChunkExecutor::new(ExecutionMode::TemporalEnsembling { k: 0.01 }).unwrap();
        ex.push(chunk(0, 1.0, 0.1, &[0.0, 0.01, 0.03])).unwrap();
        // Servo ticks at 100 Hz between the 10 Hz steps.
        let t = ex.target_at(at(1.025)).unwrap();
        assert!((x_of(&t) - 0.0025).abs() < 1e-12);
        let t = ex.target_at(at(1.15)).unwrap();
        assert!((x_of(&t) - 0.02).abs() < 1e-12);
        // Rotation is slerped: angle (about y) of 0.01 → 0.03 at half way is 0.02.
        let expected = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 0.02);
        assert!(t.target.psm1.camera_from_tool.rotation.angle_to(&expected) < 1e-12);
        assert!((t.target.psm2.jaw_rad + 0.02).abs() < 1e-12);
        // Past the last step nothing is invented.
        assert!(ex.target_at(at(1.2)).is_some());
        assert!(ex.target_at(at(1.31)).is_none());
    }

    #[test]
    fn ensembling_averages_overlapping_chunks_oldest_weighted_first() {
        let k = 0.5;
        let mut ex = ChunkExecutor::new(ExecutionMode::TemporalEnsembling { k }).unwrap();
        ex.push(chunk(0, 0.0, 0.1, &[0.0, 0.10, 0.20, 0.30]))
            .unwrap();
        ex.push(chunk(1, 0.1, 0.1, &[0.12, 0.22, 0.32, 0.42]))
            .unwrap();
        ex.push(chunk(2, 0.2, 0.1, &[0.26, 0.36, 0.46, 0.56]))
            .unwrap();
        // At step 2 (t = 0.2): predictions 0.20 (oldest), 0.22, 0.26.
        let t = ex.target_at(at(0.2)).unwrap();
        let w = [1.0, (-k).exp(), (-2.0 * k).exp()];
        let expected = (0.20 * w[0] + 0.22 * w[1] + 0.26 * w[2]) / (w[0] + w[1] + w[2]);
        assert!(
            (x_of(&t) - expected).abs() < 1e-12,
            "{} vs {expected}",
            x_of(&t)
        );
        assert_eq!(t.contributing_chunks, 3);
        assert_eq!(t.newest_sequence, 2);
        assert_eq!(t.oldest_observed_at, at(0.0));
        // At step 4 only the two newer chunks still predict.
        let t = ex.target_at(at(0.4)).unwrap();
        let expected = (0.42 + 0.46 * (-k).exp()) / (1.0 + (-k).exp());
        assert!((x_of(&t) - expected).abs() < 1e-12);
        assert_eq!(t.contributing_chunks, 2);
        assert_eq!(ex.queued_chunks(), 2, "the chunk that ended is dropped");
    }

    #[test]
    fn receding_horizon_executes_n_then_switches() {
        let mut ex =
            ChunkExecutor::new(ExecutionMode::RecedingHorizon { execute_steps: 2 }).unwrap();
        assert!(ex.wants_query(at(0.0)));
        ex.push(chunk(0, 0.0, 0.1, &[0.0, 0.1, 0.2, 0.3])).unwrap();
        assert!(!ex.wants_query(at(0.05)));
        assert!(
            ex.wants_query(at(0.1)),
            "one step before the horizon runs out"
        );
        ex.push(chunk(1, 0.1, 0.1, &[0.5, 0.6, 0.7, 0.8])).unwrap();
        assert!(!ex.wants_query(at(0.12)), "a pending chunk is waiting");
        // Still on chunk 0 until 2 steps have been executed.
        let t = ex.target_at(at(0.15)).unwrap();
        assert!((x_of(&t) - 0.15).abs() < 1e-12);
        assert_eq!(t.newest_sequence, 0);
        // At t = 0.2 chunk 1 takes over, at its own step (0.2 - 0.1) / 0.1 = 1.
        let t = ex.target_at(at(0.2)).unwrap();
        assert_eq!(t.newest_sequence, 1);
        assert!((x_of(&t) - 0.6).abs() < 1e-12);
        assert_eq!(ex.queued_chunks(), 1);
    }

    #[test]
    fn reset_discards_stale_targets() {
        let mut ex = ChunkExecutor::new(ExecutionMode::default()).unwrap();
        ex.push(chunk(0, 0.0, 0.1, &[0.0; 10])).unwrap();
        assert!(ex.target_at(at(0.3)).is_some());
        ex.reset();
        assert!(ex.target_at(at(0.3)).is_none());
        assert!(ex.wants_query(at(0.3)));
    }

    #[test]
    fn a_chunk_in_flight_during_a_resume_is_refused() {
        let mut ex = ChunkExecutor::new(ExecutionMode::default()).unwrap();
        ex.push(chunk(0, 0.0, 0.1, &[0.0; 10])).unwrap();
        // Resume at t = 0.5; the query observed at 0.45 was already running.
        ex.reset_since(at(0.5));
        let err = ex.push(chunk(1, 0.45, 0.1, &[0.0; 10])).unwrap_err();
        assert_eq!(err, ExecutionError::ObservedBeforeReset { sequence: 1 });
        assert!(ex.target_at(at(0.5)).is_none());
        ex.push(chunk(2, 0.5, 0.1, &[0.0; 10])).unwrap();
        assert_eq!(ex.target_at(at(0.52)).unwrap().oldest_observed_at, at(0.5));
    }

    #[test]
    fn bad_chunks_and_modes_are_rejected() {
        let mut ex = ChunkExecutor::new(ExecutionMode::default()).unwrap();
        assert!(matches!(
            ex.push(chunk(0, 0.0, 0.1, &[])),
            Err(ExecutionError::EmptyChunk { sequence: 0 })
        ));
        assert!(matches!(
            ex.push(chunk(1, 0.0, 0.0, &[0.0])),
            Err(ExecutionError::BadStep { .. })
        ));
        assert!(matches!(
            ex.push(chunk(1, 0.0, f64::NAN, &[0.0])),
            Err(ExecutionError::BadStep { .. })
        ));
        ex.push(chunk(2, 1.0, 0.1, &[0.0])).unwrap();
        assert!(matches!(
            ex.push(chunk(3, 1.1, 0.05, &[0.0])),
            Err(ExecutionError::StepMismatch { .. })
        ));
        let err = ex.push(chunk(4, 0.5, 0.1, &[0.0])).unwrap_err();
        assert!(err.to_string().contains("chunk 4"), "{err}");
        assert!(ChunkExecutor::new(ExecutionMode::RecedingHorizon { execute_steps: 0 }).is_err());
        assert!(ChunkExecutor::new(ExecutionMode::TemporalEnsembling { k: -1.0 }).is_err());
        assert!(ChunkExecutor::new(ExecutionMode::TemporalEnsembling { k: f64::NAN }).is_err());
    }

    /// Defect 3 of the safety review: every contributor counts, and chunks over the age
    /// limit leave the ensemble instead of weighing most in it.
    #[test]
    fn contributors_older_than_the_age_limit_leave_the_ensemble() {
        let mut ex = ChunkExecutor::new(ExecutionMode::TemporalEnsembling { k: 0.0 }).unwrap();
        ex.set_max_age_s(0.25);
        // Chunk q predicts x = q (a policy that changes its mind every query).
        for q in 0..6u64 {
            ex.push(chunk(q, q as f64 * 0.1, 0.1, &[q as f64; 20]))
                .unwrap();
        }
        // At 0.5 s the chunks observed at 0.0, 0.1 and 0.2 are older than 0.25 s.
        let t = ex.target_at(at(0.5)).unwrap();
        assert_eq!(t.contributing_chunks, 3);
        assert_eq!(t.oldest_observed_at, at(0.3));
        assert!((x_of(&t) - 4.0).abs() < 1e-12, "{}", x_of(&t));
        assert_eq!(t.policy, Some(PolicyId(7)));
        // Without the limit the oldest chunks are averaged in.
        let mut ex = ChunkExecutor::new(ExecutionMode::TemporalEnsembling { k: 0.0 }).unwrap();
        for q in 0..6u64 {
            ex.push(chunk(q, q as f64 * 0.1, 0.1, &[q as f64; 20]))
                .unwrap();
        }
        assert_eq!(ex.target_at(at(0.5)).unwrap().oldest_observed_at, at(0.0));
    }

    #[test]
    fn provenance_covers_every_contributor() {
        let mut ex = ChunkExecutor::new(ExecutionMode::TemporalEnsembling { k: 0.0 }).unwrap();
        let mut old = chunk(0, 1.0, 0.1, &[0.0; 20]);
        old.anchor_measured_at = Bimanual::new(at(1.0), at(0.97));
        old.frames_span_s = 0.04;
        ex.push(old).unwrap();
        let mut new = chunk(1, 1.1, 0.1, &[0.0; 20]);
        new.policy = PolicyId(8);
        ex.push(new).unwrap();
        let t = ex.target_at(at(1.15)).unwrap();
        assert!((t.max_anchor_skew_s - 0.03).abs() < 1e-9);
        assert!((t.max_frames_span_s - 0.04).abs() < 1e-12);
        assert_eq!(t.policy, None, "contributors of two policies");
        assert_eq!(t.newest_sequence, 1);
    }

    #[test]
    fn receding_horizon_does_not_execute_an_expired_chunk() {
        let mut ex =
            ChunkExecutor::new(ExecutionMode::RecedingHorizon { execute_steps: 8 }).unwrap();
        ex.set_max_age_s(0.5);
        ex.push(chunk(0, 0.0, 0.1, &[0.0; 20])).unwrap();
        assert!(ex.target_at(at(0.45)).is_some());
        assert!(ex.target_at(at(0.55)).is_none());
    }

    #[test]
    fn timing_is_checked_against_the_age_limit_with_an_explanation() {
        let ens = ExecutionMode::TemporalEnsembling { k: 0.01 };
        // ACT in the paper: 100 steps; at 30 Hz and a 0.5 s limit, 15 chunks are averaged.
        assert_eq!(check_timing(ens, 1.0 / 30.0, 100, 0.5, 0.05), Ok(15));
        let e = check_timing(ens, 0.5, 100, 0.5, 0.1).unwrap_err();
        assert!(
            e.0.contains("max_chunk_age_s") && e.0.contains("600 ms"),
            "{e}"
        );
        let rh = ExecutionMode::RecedingHorizon { execute_steps: 8 };
        assert_eq!(check_timing(rh, 0.05, 32, 0.5, 0.05), Ok(1));
        let e = check_timing(rh, 0.1, 32, 0.5, 0.05).unwrap_err();
        assert!(e.0.contains("Execute at most 4 steps"), "{e}");
        assert!(check_timing(rh, 0.01, 4, 0.5, 0.0).is_err());
    }

    #[test]
    fn jittered_observation_times_snap_to_the_policy_grid() {
        let mut ex = ChunkExecutor::new(ExecutionMode::TemporalEnsembling { k: 0.0 }).unwrap();
        ex.push(chunk(0, 0.0, 0.1, &[0.0, 0.1, 0.2])).unwrap();
        // Captured 3 ms late: still step 1.
        ex.push(chunk(1, 0.103, 0.1, &[0.2, 0.3, 0.4])).unwrap();
        let t = ex.target_at(at(0.1)).unwrap();
        assert!((x_of(&t) - 0.15).abs() < 1e-12);
        assert_eq!(t.contributing_chunks, 2);
    }

    #[test]
    fn identical_overlapping_chunks_reproduce_the_trajectory() {
        // A policy that always predicts the same absolute trajectory must be executed exactly.
        let traj: Vec<f64> = (0..120).map(|i| 0.001 * f64::from(i)).collect();
        let mut ex = ChunkExecutor::new(ExecutionMode::TemporalEnsembling { k: 0.01 }).unwrap();
        for q in 0..20usize {
            ex.push(chunk(q as u64, q as f64 * 0.1, 0.1, &traj[q..q + 100]))
                .unwrap();
            for tick in 0..10 {
                let now = q as f64 * 0.1 + f64::from(tick) * 0.01;
                let t = ex.target_at(at(now)).unwrap();
                let expected = 0.001 * now / 0.1;
                assert!((x_of(&t) - expected).abs() < 1e-12);
                let r = both(expected);
                assert!(
                    rotation_distance_rad(
                        &t.target.psm1.camera_from_tool,
                        &r.psm1.camera_from_tool
                    ) < 1e-9
                );
            }
        }
    }

    mod properties {
        use super::*;
        use proptest::prelude::*;

        proptest! {
            #![proptest_config(ProptestConfig::with_cases(300))]

            /// Every ensembled position lies within the range of the predictions made for
            /// its two neighbouring steps, whatever the weights.
            #[test]
            fn ensembled_targets_stay_within_the_predictions(
                k in 0.0..2.0f64,
                chunk_len in 2usize..30,
                values in prop::collection::vec(prop::collection::vec(-0.05..0.05f64, 30), 1..30),
                probe in 0.0..1.0f64,
            ) {
                let mut ex = ChunkExecutor::new(ExecutionMode::TemporalEnsembling { k }).unwrap();
                for (q, xs) in values.iter().enumerate() {
                    ex.push(chunk(q as u64, q as f64 * 0.1, 0.1, &xs[..chunk_len])).unwrap();
                }
                let last = values.len() - 1;
                let now_s = (last as f64 + probe * (chunk_len as f64 - 1.0).min(1.0)) * 0.1;
                let t = ex.target_at(at(now_s)).unwrap();
                let s0 = (now_s / 0.1 + 1e-9).floor() as usize;
                let mut lo = f64::INFINITY;
                let mut hi = f64::NEG_INFINITY;
                for (q, xs) in values.iter().enumerate() {
                    for s in [s0, s0 + 1] {
                        if s >= q && s - q < chunk_len {
                            lo = lo.min(xs[s - q]);
                            hi = hi.max(xs[s - q]);
                        }
                    }
                }
                let x = x_of(&t);
                prop_assert!(x >= lo - 1e-12 && x <= hi + 1e-12, "{x} not in [{lo}, {hi}]");
            }

            /// Receding horizon executes exactly the interpolated elements of the right chunk.
            #[test]
            fn receding_horizon_samples_the_executing_chunk(
                n in 1usize..8,
                chunk_len in 8usize..16,
                queries in 1usize..6,
                tick_fraction in 0.0..1.0f64,
            ) {
                let mut ex = ChunkExecutor::new(ExecutionMode::RecedingHorizon { execute_steps: n }).unwrap();
                // Chunk q is observed at q·n steps, predicting x = 1000·q + j for element j.
                let value = |q: usize, j: usize| 1000.0 * q as f64 + j as f64;
                for q in 0..queries {
                    let xs: Vec<f64> = (0..chunk_len).map(|j| value(q, j)).collect();
                    ex.push(chunk(q as u64, (q * n) as f64 * 0.1, 0.1, &xs)).unwrap();
                    // Execute ticks of this chunk's horizon before the next arrives.
                    for tick in 0..(n * 10) {
                        let u = (q * n) as f64 + (tick as f64 + tick_fraction) / 10.0;
                        let Some(t) = ex.target_at(at(u * 0.1)) else { continue };
                        let local = u - (q * n) as f64;
                        let expected = value(q, 0) + local;
                        prop_assert!((x_of(&t) - expected).abs() < 1e-6, "q {q} u {u}: {} vs {expected}", x_of(&t));
                        prop_assert_eq!(t.newest_sequence, q as u64);
                    }
                }
            }
        }
    }
}

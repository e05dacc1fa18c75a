//! The simulator's scripted expert wrapped as a chunk-emitting POLICY: a stand-in for a
//! trained ACT model, before any network exists.
//!
//! Queried with a snapshot of the simulator (a [`Simulator`] copy, which "sees the world as
//! it is", as camera images do), it returns a chunk of future targets decoded against the
//! pose MEASURED at observation time, in a chosen [`ActionRepresentation`]. It is what a
//! perfect model trained in a calibrated world would emit, so the console can show the
//! paper's result on one scene: camera-centric actions land wrong by the robot's kinematic
//! error (REPORTED ≠ TRUE), relative ones land right.
//!
//! # How a chunk is made
//! Per query, a copy of the expert (from the latest checkpoint, below) is rolled out on a
//! copy of the snapshot for [`ScriptedPolicy::chunk_len`] policy steps of
//! [`ScriptedPolicy::step_s`] (each `step_s / robot step` fixed simulator steps). At rollout
//! step `j` the expert's goal `g_j` (REPORTED frame, already corrected) is turned back into
//! the TRUE desired pose `d_j = true_j · measured_j⁻¹ · g_j` (the copy's true and measured
//! `camera_from_tool` at step `j`; see [`crate::tasks::motion::corrected_goal`]). The
//! "model's output" is `d_j` encoded against the TRUE anchor (the true pose at the snapshot);
//! the chunk's target is that encoding DECODED against the MEASURED anchor (`measured_cp` at
//! the snapshot, what the console knows):
//!
//! - camera-centric: the target is `d_j` itself (an absolute pose, wrong by the kinematic
//!   error);
//! - tool-centric: `measured₀ · true₀⁻¹ · d_j` (the relative motion, which is right);
//! - hybrid-relative: in between (translation in camera axes, rotation relative).
//!
//! The jaw is absolute in every representation. The rollout copy is commanded with the
//! DECODED targets, so it predicts what the real robot will do in that representation, and
//! the expert's phases evolve as they will in reality (a missed grasp under camera-centric
//! is retried, then given up).
//!
//! # Policy time
//! The experts' plans are driven by time, but the real robot may pause (deadman released)
//! for any length of time. So the expert runs on a POLICY time `τ` the caller passes with
//! each query (the console: its cumulative time spent running the policy), element `j` of a
//! chunk being acted at `τ + j · step_s`. After each rollout step the expert is checkpointed;
//! the next query at `τ'` resumes from the latest checkpoint at or before `τ'` (never one
//! from the future), or from a fresh expert if every checkpoint is later (a new episode).
//! [`ScriptedPolicy::reset`] starts over explicitly.
//!
//! # Cost
//! A query steps the simulator `chunk_len · step_s` seconds ahead (tens to hundreds of
//! milliseconds of CPU). The knot expert REHEARSES its wrap on a copy of the simulator inside
//! one step (seconds of CPU), in each query whose rollout reaches that point. Run queries on
//! an inference thread that may wait, never on the control loop. The knot expert only
//! rehearses when the snapshot's clock agrees with the policy time (no pause since the
//! episode started): its rehearsal drives the expert with the simulator's own clock, which
//! otherwise would jump its plans; after a pause it makes its drawn wrap unrehearsed.

use srt_core::backend::{ArmCommand, RobotCommand};
use srt_core::frames::{ArmId, ArmTarget, Bimanual, BimanualTarget, Pose, pose_is_finite};
use srt_core::representation::{
    ActionRepresentation, ActionVector, DecodeError, decode_action, encode_action,
};
use thiserror::Error;

use crate::simulator::Simulator;
use crate::tasks::knot_tying::KnotTyingExpert;
use crate::tasks::needle_handover::NeedleHandoverExpert;
use crate::tasks::tissue_lift::TissueLiftExpert;
use crate::tasks::{Expert, ExpertObservation, SuccessReport, Task, TaskSpec};

/// Two policy times closer than this are the same instant, s (the caller adds up steps in
/// floating point).
const TIME_TOLERANCE_S: f64 = 1e-6;

/// Chunk length and policy step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScriptedPolicyConfig {
    /// Targets per chunk.
    pub chunk_len: usize,
    /// Time between consecutive targets, s; a whole multiple of the simulator's fixed step.
    pub step_s: f64,
}

impl Default for ScriptedPolicyConfig {
    fn default() -> Self {
        ScriptedPolicyConfig {
            chunk_len: 50,
            step_s: 0.01,
        }
    }
}

/// One query's answer.
#[derive(Debug, Clone)]
pub struct ScriptedChunk {
    /// Absolute targets (camera frame, as `servo_cp` takes them), decoded against the
    /// measured anchor: element `j` is for the snapshot's time + `j · step_s`.
    pub targets: Vec<BimanualTarget>,
    /// The 20-number actions (in the policy's representation, against the TRUE anchor) that
    /// decode to [`ScriptedChunk::targets`] with the measured anchor: what a model would have
    /// emitted, for recording and overlays.
    pub encoded: Vec<ActionVector>,
    /// Where the expert wanted each TRUE tool (TRUE camera frame), element by element: the
    /// ground truth a target should make the tool reach.
    pub desired: Vec<BimanualTarget>,
    /// The expert's phase while making each element.
    pub phases: Vec<&'static str>,
    /// The expert's phase at the first element.
    pub phase: &'static str,
    /// Whether the expert had nothing left to do by the chunk's end.
    pub finished: bool,
    /// The first element after which the expert had nothing left to do (later elements hold
    /// still), if any.
    pub finished_at: Option<usize>,
    /// The task's detector on the rollout's final state: what executing the whole chunk is
    /// predicted to achieve.
    pub success: SuccessReport,
}

/// Why a query failed.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ScriptedPolicyError {
    /// The snapshot is of another task.
    #[error("the snapshot is of task {snapshot}, but this scripted policy runs {policy}")]
    WrongTask {
        /// The policy's task.
        policy: Task,
        /// The snapshot's task.
        snapshot: Task,
    },
    /// The configuration is unusable.
    #[error("scripted policy configuration: {0}")]
    Config(String),
    /// The policy step is not a whole number of simulator steps.
    #[error(
        "the policy step {step_s} s is not a whole multiple of the simulator's step {robot_step_s} s"
    )]
    StepMismatch {
        /// The policy step, s.
        step_s: f64,
        /// The simulator's fixed step, s.
        robot_step_s: f64,
    },
    /// The policy time is NaN or infinite.
    #[error("policy time {0} s is not finite")]
    NonFiniteTime(f64),
    /// A pose at observation time is not finite.
    #[error("the {which} pose of {arm} at observation time is not finite")]
    NonFiniteAnchor {
        /// The arm.
        arm: ArmId,
        /// `measured` or `true`.
        which: &'static str,
    },
    /// A rollout target did not decode.
    #[error(transparent)]
    Decode(#[from] DecodeError),
}

/// The task's expert, as a concrete (cloneable) value.
#[derive(Debug, Clone)]
enum TaskExpert {
    TissueLift(TissueLiftExpert),
    NeedleHandover(NeedleHandoverExpert),
    KnotTying(Box<KnotTyingExpert>),
}

impl TaskExpert {
    fn new(spec: &TaskSpec, seed: u64) -> TaskExpert {
        match spec.task {
            Task::TissueLift => TaskExpert::TissueLift(TissueLiftExpert::new(spec, seed)),
            Task::NeedleHandover => {
                TaskExpert::NeedleHandover(NeedleHandoverExpert::new(spec, seed))
            }
            Task::KnotTying => TaskExpert::KnotTying(Box::new(KnotTyingExpert::new(spec, seed))),
        }
    }

    fn get(&self) -> &dyn Expert {
        match self {
            TaskExpert::TissueLift(e) => e,
            TaskExpert::NeedleHandover(e) => e,
            TaskExpert::KnotTying(e) => e.as_ref(),
        }
    }

    fn get_mut(&mut self) -> &mut dyn Expert {
        match self {
            TaskExpert::TissueLift(e) => e,
            TaskExpert::NeedleHandover(e) => e,
            TaskExpert::KnotTying(e) => e.as_mut(),
        }
    }
}

/// The expert ready to act at `time_s` (it has acted at every earlier step of its rollout).
#[derive(Debug, Clone)]
struct Checkpoint {
    time_s: f64,
    expert: TaskExpert,
}

/// The scripted expert as a chunking policy; see the [module docs](self).
#[derive(Debug, Clone)]
pub struct ScriptedPolicy {
    spec: TaskSpec,
    seed: u64,
    representation: ActionRepresentation,
    config: ScriptedPolicyConfig,
    /// The expert as it starts an episode.
    fresh: TaskExpert,
    /// The checkpoint the last query started from (unless it started fresh), then one per
    /// step of its rollout, in time order.
    checkpoints: Vec<Checkpoint>,
}

impl ScriptedPolicy {
    /// The task's scripted expert (its demonstration varied by `seed`, as
    /// [`crate::tasks::expert_for`]) as a policy in `representation`.
    pub fn new(
        spec: &TaskSpec,
        seed: u64,
        representation: ActionRepresentation,
        config: ScriptedPolicyConfig,
    ) -> Result<ScriptedPolicy, ScriptedPolicyError> {
        if config.chunk_len == 0 {
            return Err(ScriptedPolicyError::Config(
                "chunk_len must be at least 1".to_owned(),
            ));
        }
        if !(config.step_s.is_finite() && config.step_s > 0.0) {
            return Err(ScriptedPolicyError::Config(format!(
                "step_s must be a positive number of seconds, got {}",
                config.step_s
            )));
        }
        Ok(ScriptedPolicy {
            spec: spec.clone(),
            seed,
            representation,
            config,
            fresh: TaskExpert::new(spec, seed),
            checkpoints: Vec::new(),
        })
    }

    /// The task.
    pub fn task(&self) -> Task {
        self.spec.task
    }

    /// The representation chunks are made in.
    pub fn representation(&self) -> ActionRepresentation {
        self.representation
    }

    /// Changes the representation; the expert's progress is kept.
    pub fn set_representation(&mut self, representation: ActionRepresentation) {
        self.representation = representation;
    }

    /// Targets per chunk.
    pub fn chunk_len(&self) -> usize {
        self.config.chunk_len
    }

    /// Time between consecutive targets, s.
    pub fn step_s(&self) -> f64 {
        self.config.step_s
    }

    /// Starts over with a fresh expert (a new episode; policy time restarts at whatever the
    /// next query passes).
    pub fn reset(&mut self) {
        self.fresh = TaskExpert::new(&self.spec, self.seed);
        self.checkpoints.clear();
    }

    /// The chunk for the state `snapshot` holds, the expert acting at policy time
    /// `policy_time_s` for the first element. Steps a copy of the snapshot `chunk_len ·
    /// step_s` seconds ahead (and the knot expert may rehearse): see the [module
    /// docs](self) for the cost.
    pub fn query(
        &mut self,
        snapshot: &Simulator,
        policy_time_s: f64,
    ) -> Result<ScriptedChunk, ScriptedPolicyError> {
        if !policy_time_s.is_finite() {
            return Err(ScriptedPolicyError::NonFiniteTime(policy_time_s));
        }
        let snapshot_task = snapshot.spec().task;
        if snapshot_task != self.spec.task {
            return Err(ScriptedPolicyError::WrongTask {
                policy: self.spec.task,
                snapshot: snapshot_task,
            });
        }
        let step_s = self.config.step_s;
        let robot_step_s = snapshot.robot().config().step_s;
        let ratio = step_s / robot_step_s;
        let per_step = ratio.round();
        if per_step < 1.0 || (ratio - per_step).abs() > 1e-6 * ratio {
            return Err(ScriptedPolicyError::StepMismatch {
                step_s,
                robot_step_s,
            });
        }
        let per_step = per_step as u64;

        let (measured0, true0) = {
            let obs = snapshot.observation();
            (obs.measured_camera_from_tool, obs.true_camera_from_tool)
        };
        for arm in ArmId::ALL {
            if !pose_is_finite(measured0.get(arm)) {
                return Err(ScriptedPolicyError::NonFiniteAnchor {
                    arm,
                    which: "measured",
                });
            }
            if !pose_is_finite(true0.get(arm)) {
                return Err(ScriptedPolicyError::NonFiniteAnchor { arm, which: "true" });
            }
        }

        // The latest checkpoint not after the query; a fresh expert if all are later.
        let start = self
            .checkpoints
            .iter()
            .rev()
            .find(|c| c.time_s <= policy_time_s + TIME_TOLERANCE_S)
            .cloned();
        let mut expert = start
            .as_ref()
            .map_or_else(|| self.fresh.clone(), |c| c.expert.clone());

        let n = self.config.chunk_len;
        let mut targets = Vec::with_capacity(n);
        let mut encoded = Vec::with_capacity(n);
        let mut desired_all = Vec::with_capacity(n);
        let mut phases = Vec::with_capacity(n);
        let mut checkpoints = Vec::with_capacity(n + 1);
        checkpoints.extend(start);
        let mut finished_at = None;
        let mut copy = snapshot.clone();
        for j in 0..n {
            let now_s = policy_time_s + j as f64 * step_s;
            let (goals, measured, truth) = {
                let mut obs: ExpertObservation<'_> = copy.observation();
                // Rehearsals run on the simulator's own clock: only where it agrees.
                if (obs.time_s - now_s).abs() > TIME_TOLERANCE_S {
                    obs.simulator = None;
                }
                obs.time_s = now_s;
                let goals = expert.get_mut().act(&obs);
                (
                    goals,
                    obs.measured_camera_from_tool,
                    obs.true_camera_from_tool,
                )
            };
            let desired = Bimanual::new(ArmId::Psm1, ArmId::Psm2)
                .map(|_, arm| true_desired(measured.get(arm), truth.get(arm), goals.get(arm)));
            let action = encode_action(self.representation, &true0, &desired);
            let decoded = decode_action(self.representation, &measured0, &action, j)?;
            for (arm, target) in decoded.iter() {
                // A refusal is the real robot's too; the console sees it in the state.
                let _ = copy.robot_mut().command(RobotCommand {
                    arm,
                    command: ArmCommand::ServoCp {
                        camera_from_tool: target.camera_from_tool,
                        jaw_rad: target.jaw_rad,
                    },
                });
            }
            for _ in 0..per_step {
                copy.step();
            }
            let e = expert.get();
            phases.push(e.phase());
            if finished_at.is_none() && e.finished() {
                finished_at = Some(j);
            }
            checkpoints.push(Checkpoint {
                time_s: policy_time_s + (j + 1) as f64 * step_s,
                expert: expert.clone(),
            });
            targets.push(decoded);
            encoded.push(action);
            desired_all.push(desired);
        }
        self.checkpoints = checkpoints;
        Ok(ScriptedChunk {
            targets,
            encoded,
            desired: desired_all,
            phase: phases
                .first()
                .copied()
                .unwrap_or_else(|| expert.get().phase()),
            phases,
            finished: expert.get().finished(),
            finished_at,
            success: copy.success(),
        })
    }
}

/// The TRUE desired pose behind a corrected goal: `true · measured⁻¹ · goal` (the inverse of
/// [`crate::tasks::motion::corrected_goal`]).
fn true_desired(measured: &Pose, truth: &Pose, goal: &ArmTarget) -> ArmTarget {
    ArmTarget::new(
        truth * measured.inverse() * goal.camera_from_tool,
        goal.jaw_rad,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{UnitQuaternion, Vector3};
    use srt_core::frames::{pose_from_parts, rotation_distance_rad, translation_distance_m};

    use crate::tasks::motion::corrected_goal;

    #[test]
    fn the_true_desired_pose_inverts_the_correction() {
        let measured = pose_from_parts(
            Vector3::new(0.01, -0.02, 0.11),
            UnitQuaternion::from_euler_angles(0.1, -0.2, 0.3),
        );
        let truth = pose_from_parts(
            Vector3::new(0.013, -0.018, 0.104),
            UnitQuaternion::from_euler_angles(0.12, -0.19, 0.33),
        );
        let desired = pose_from_parts(
            Vector3::new(0.02, 0.0, 0.1),
            UnitQuaternion::from_euler_angles(0.0, 0.4, -0.1),
        );
        let goal = corrected_goal(&measured, &truth, &desired, 0.3);
        let back = true_desired(&measured, &truth, &goal);
        assert!(translation_distance_m(&back.camera_from_tool, &desired) < 1e-12);
        assert!(rotation_distance_rad(&back.camera_from_tool, &desired) < 1e-12);
        assert!((back.jaw_rad - 0.3).abs() < 1e-15);
    }

    #[test]
    fn bad_configurations_are_refused() {
        let spec = TaskSpec::default_for(Task::TissueLift).unwrap();
        for config in [
            ScriptedPolicyConfig {
                chunk_len: 0,
                step_s: 0.01,
            },
            ScriptedPolicyConfig {
                chunk_len: 10,
                step_s: f64::NAN,
            },
            ScriptedPolicyConfig {
                chunk_len: 10,
                step_s: -0.01,
            },
        ] {
            let e = ScriptedPolicy::new(&spec, 0, ActionRepresentation::ToolCentric, config)
                .unwrap_err();
            assert!(matches!(e, ScriptedPolicyError::Config(_)), "{e}");
        }
    }
}

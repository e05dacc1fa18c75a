//! A task's file: the scene, the object, where it starts, what counts as success, how the
//! scripted expert moves. One TOML file per task in `assets/scenes/<id>.toml`.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use srt_core::assets::{AssetRootError, asset_path};
use srt_core::frames::ArmId;
use srt_core::toml_file::{self, TomlFile};

use super::Task;
use super::motion::uniform;
use crate::scene::{Checker, NeedleSpec, SceneError, SceneSpec, ThreadSpec, TissueSpec};

/// Everything that defines one task.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TaskSpec {
    /// Which task.
    pub task: Task,
    /// Table, pad, instruments, solver.
    #[serde(default)]
    pub scene: SceneSpec,
    /// The needle (needle handover).
    #[serde(default)]
    pub needle: Option<NeedleSpec>,
    /// The tissue flap (tissue lift).
    #[serde(default)]
    pub tissue: Option<TissueSpec>,
    /// The thread (knot tying).
    #[serde(default)]
    pub thread: Option<ThreadSpec>,
    /// The randomized start state.
    pub start: StartSpec,
    /// Success thresholds.
    #[serde(default)]
    pub success: SuccessSpec,
    /// The scripted expert.
    #[serde(default)]
    pub expert: ExpertSpec,
    /// An episode ends after this long, s.
    #[serde(default = "default_max_duration_s")]
    pub max_duration_s: f64,
}

fn default_max_duration_s() -> f64 {
    40.0
}

/// Where the object starts: its reference point (tissue corner, needle centre, thread
/// anchor) uniformly in a box on the pad, its heading uniformly in a range.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StartSpec {
    /// Centre of the box, workspace x and y, m.
    pub center_m: [f64; 2],
    /// Half extents of the box along x and y, m.
    pub half_extents_m: [f64; 2],
    /// Heading range about workspace z, rad (`[min, max]`).
    pub yaw_rad: [f64; 2],
}

impl StartSpec {
    /// A start drawn from the box and the heading range: x, y (m) and yaw (rad), in that
    /// order of draws.
    pub fn sample(&self, rng: &mut rand_chacha::ChaCha8Rng) -> (f64, f64, f64) {
        let x = uniform(
            rng,
            self.center_m[0] - self.half_extents_m[0],
            self.center_m[0] + self.half_extents_m[0],
        );
        let y = uniform(
            rng,
            self.center_m[1] - self.half_extents_m[1],
            self.center_m[1] + self.half_extents_m[1],
        );
        (x, y, uniform(rng, self.yaw_rad[0], self.yaw_rad[1]))
    }
}

/// Thresholds of the success detectors.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SuccessSpec {
    /// Tissue lift: the held corner must be this far above where it lay, m.
    pub lift_threshold_m: f64,
    /// Tissue lift: the held particle must be within this distance of the corner, m.
    pub corner_reach_m: f64,
    /// Needle handover: the needle's lowest point must be this far above the pad, m.
    pub needle_clearance_m: f64,
    /// Knot tying: the knot determinant must be at least this (3: a trefoil).
    pub min_determinant: u64,
}

impl Default for SuccessSpec {
    fn default() -> Self {
        SuccessSpec {
            lift_threshold_m: 0.015,
            corner_reach_m: 0.005,
            needle_clearance_m: 0.002,
            min_determinant: 3,
        }
    }
}

/// How the scripted expert moves. Every duration and distance is jittered per seed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ExpertSpec {
    /// Mean translation speed of a move, m/s (the peak is about twice it).
    pub speed_m_s: f64,
    /// Mean rotation speed of a move, rad/s.
    pub angular_speed_rad_s: f64,
    /// Relative spread of speeds between demonstrations (0.2 = ±20 %).
    pub speed_jitter: f64,
    /// Spread of waypoints, m (uniform in ±this per axis).
    pub waypoint_jitter_m: f64,
    /// Jaw opening while approaching, rad.
    pub open_jaw_rad: f64,
    /// Jaw command when gripping (negative squeezes), rad.
    pub grip_jaw_rad: f64,
    /// Jaw speed, rad/s.
    pub jaw_speed_rad_s: f64,
    /// Pause between phases, s.
    pub pause_s: f64,
    /// Height of the hover waypoint above a grasp, m.
    pub hover_m: f64,
    /// How far the object is lifted, m.
    pub lift_m: f64,
    /// Longest wait for a grasp to take before retrying, s.
    pub grasp_timeout_s: f64,
    /// Needle handover: the arm that picks the needle up (the other receives it); `None`
    /// picks by the needle's side.
    pub first_arm: Option<ArmId>,
}

impl Default for ExpertSpec {
    fn default() -> Self {
        ExpertSpec {
            speed_m_s: 0.02,
            angular_speed_rad_s: 0.8,
            speed_jitter: 0.2,
            waypoint_jitter_m: 0.002,
            open_jaw_rad: 0.8,
            grip_jaw_rad: -0.3,
            jaw_speed_rad_s: 1.5,
            pause_s: 0.2,
            hover_m: 0.015,
            lift_m: 0.025,
            grasp_timeout_s: 1.5,
            first_arm: None,
        }
    }
}

/// Where the project's task files are (`scenes/` under the asset root).
pub fn default_scene_dir() -> Result<PathBuf, AssetRootError> {
    asset_path("scenes")
}

impl TomlFile for TaskSpec {
    type Error = SceneError;

    fn validate(&self, path: &Path) -> Result<(), SceneError> {
        TaskSpec::validate(self, path)
    }
}

impl TaskSpec {
    /// Reads and checks a task file.
    pub fn load(path: &Path) -> Result<TaskSpec, SceneError> {
        toml_file::load(path)
    }

    /// Parses and checks the text of a task file; `path` names it in errors.
    pub fn parse(path: &Path, text: &str) -> Result<TaskSpec, SceneError> {
        toml_file::parse(path, text)
    }

    /// The project's file for `task` (`assets/scenes/<id>.toml`).
    pub fn default_for(task: Task) -> Result<TaskSpec, SceneError> {
        TaskSpec::load(&default_scene_dir()?.join(format!("{}.toml", task.id())))
    }

    /// Range checks; errors name `path` and the field.
    pub fn validate(&self, path: &Path) -> Result<(), SceneError> {
        let c = Checker::new(path);
        c.scene(&self.scene)?;
        match self.task {
            Task::NeedleHandover => match &self.needle {
                Some(n) => c.needle(n)?,
                None => {
                    return Err(
                        c.invalid("needle", "needle_handover needs a [needle] section".into())
                    );
                }
            },
            Task::TissueLift => match &self.tissue {
                Some(t) => c.tissue(t)?,
                None => {
                    return Err(c.invalid("tissue", "tissue_lift needs a [tissue] section".into()));
                }
            },
            Task::KnotTying => match &self.thread {
                Some(t) => c.thread(t)?,
                None => {
                    return Err(c.invalid("thread", "knot_tying needs a [thread] section".into()));
                }
            },
        }
        let s = &self.start;
        for (i, v) in s.center_m.iter().enumerate() {
            c.range(&format!("start.center_m[{i}]"), *v, -0.1, 0.1)?;
        }
        for (i, v) in s.half_extents_m.iter().enumerate() {
            c.range(&format!("start.half_extents_m[{i}]"), *v, 0.0, 0.05)?;
        }
        for (i, v) in s.yaw_rad.iter().enumerate() {
            c.range(&format!("start.yaw_rad[{i}]"), *v, -7.0, 7.0)?;
        }
        if s.yaw_rad[0] > s.yaw_rad[1] {
            return Err(c.invalid(
                "start.yaw_rad",
                format!("must be [min, max], got {:?}", s.yaw_rad),
            ));
        }
        let pad = &self.scene.pad;
        for axis in 0..2 {
            let lo = s.center_m[axis] - s.half_extents_m[axis];
            let hi = s.center_m[axis] + s.half_extents_m[axis];
            let (pad_lo, pad_hi) = (
                pad.center_m[axis] - 0.5 * pad.size_m[axis],
                pad.center_m[axis] + 0.5 * pad.size_m[axis],
            );
            if lo < pad_lo || hi > pad_hi {
                return Err(c.invalid(
                    "start.center_m",
                    format!(
                        "the start box [{lo}, {hi}] along axis {axis} leaves the pad [{pad_lo}, {pad_hi}]"
                    ),
                ));
            }
        }
        if self.task == Task::TissueLift {
            super::tissue_lift::check_fits(self).map_err(|e| c.invalid("start", e))?;
        }
        let k = &self.success;
        c.range("success.lift_threshold_m", k.lift_threshold_m, 1e-3, 0.2)?;
        c.range("success.corner_reach_m", k.corner_reach_m, 1e-4, 0.05)?;
        c.range("success.needle_clearance_m", k.needle_clearance_m, 0.0, 0.1)?;
        if !(2..=1000).contains(&k.min_determinant) {
            return Err(c.invalid(
                "success.min_determinant",
                format!("must be in [2, 1000], got {}", k.min_determinant),
            ));
        }
        let e = &self.expert;
        c.range("expert.speed_m_s", e.speed_m_s, 1e-3, 0.1)?;
        c.range(
            "expert.angular_speed_rad_s",
            e.angular_speed_rad_s,
            0.05,
            3.0,
        )?;
        c.range("expert.speed_jitter", e.speed_jitter, 0.0, 0.5)?;
        c.range("expert.waypoint_jitter_m", e.waypoint_jitter_m, 0.0, 0.005)?;
        c.range("expert.open_jaw_rad", e.open_jaw_rad, 0.2, 1.3)?;
        c.range("expert.grip_jaw_rad", e.grip_jaw_rad, -0.69, 0.1)?;
        c.range("expert.jaw_speed_rad_s", e.jaw_speed_rad_s, 0.1, 6.0)?;
        c.range("expert.pause_s", e.pause_s, 0.0, 2.0)?;
        c.range("expert.hover_m", e.hover_m, 0.003, 0.05)?;
        c.range("expert.lift_m", e.lift_m, 0.0, 0.06)?;
        c.range("expert.grasp_timeout_s", e.grasp_timeout_s, 0.2, 10.0)?;
        c.range("max_duration_s", self.max_duration_s, 1.0, 600.0)?;
        Ok(())
    }
}

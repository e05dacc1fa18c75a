//! (in progress)

use rand_chacha::ChaCha8Rng;
use srt_core::frames::{ArmTarget, Bimanual};

use super::motion::ArmPlan;
use super::{Expert, ExpertObservation, SuccessReport, TaskSpec, plan_targets, plans_from};
use crate::scene::{Scene, SceneError};

pub(crate) fn populate(
    _spec: &TaskSpec,
    _scene: &mut Scene,
    _rng: &mut ChaCha8Rng,
) -> Result<(), SceneError> {
    Ok(())
}

pub(crate) fn success(_spec: &TaskSpec, _scene: &Scene) -> SuccessReport {
    SuccessReport::fail("not implemented".into())
}

/// The scripted expert.
#[derive(Debug, Clone)]
pub struct TissueLiftExpert {
    plans: Option<Bimanual<ArmPlan>>,
}

impl TissueLiftExpert {
    /// The expert for `spec`, varied by `seed`.
    pub fn new(_spec: &TaskSpec, _seed: u64) -> TissueLiftExpert {
        TissueLiftExpert { plans: None }
    }
}

impl Expert for TissueLiftExpert {
    fn act(&mut self, obs: &ExpertObservation<'_>) -> Bimanual<ArmTarget> {
        let plans = self.plans.get_or_insert_with(|| plans_from(obs));
        plan_targets(plans, obs)
    }
    fn phase(&self) -> &'static str {
        "todo"
    }
    fn finished(&self) -> bool {
        true
    }
}

//! The physical scene: table, pad, the two instruments, and the task's object (a rigid needle
//! in rapier, or an XPBD tissue flap or thread), with grasping from jaw contact.
//!
//! Everything lives in the workspace frame (origin on the table top below the view centre,
//! z up). Each [`Scene::step`] takes the TRUE tool poses: the instruments are kinematic rapier
//! bodies that follow them (so contacts see their velocity), rapier advances the rigid
//! bodies, and the deformables advance on their own fixed step with the instruments as moving
//! colliders.
//!
//! Grasping: an object is held when, while the jaw is closing, BOTH gripping faces touch it.
//! From then on the jaw cannot close past the angle where it met the object
//! ([`Scene::jaw_blocked_rad`]), and a grasp constraint (a rapier fixed joint to the tool, or
//! XPBD attachments of the pinched particles) holds it while the jaw stays closed. Opening the
//! jaw past that angle releases it; pulled too far from the jaws it slips out.

mod convert;
mod error;
pub mod instrument;
pub mod needle;
pub mod spec;

use nalgebra::{Point3, Translation3, UnitQuaternion, Vector2, Vector3};
use rapier3d::parry::query;
use rapier3d::parry::shape::Cuboid;
use rapier3d::prelude::{
    ColliderBuilder, ColliderHandle, FixedJointBuilder, Group, ImpulseJointHandle,
    InteractionGroups, InteractionTestMode, PhysicsWorld, RigidBodyBuilder, RigidBodyHandle,
    SharedShape,
};
use srt_core::frames::{ArmId, Bimanual, Pose};
use srt_xpbd::{AttachmentId, Collider, PadEdge, Rope, RopeParams, TissuePad, TissueParams};

pub use convert::{from_rapier, to_rapier};
pub use error::SceneError;
pub use instrument::{InstrumentGeometry, InstrumentPose, Jaw};
pub use needle::NeedleGeometry;
pub use spec::{
    Checker, GraspSpec, InstrumentSpec, NeedleSpec, PadSpec, PhysicsSpec, SceneSpec, TableSpec,
    ThreadSpec, TissueSpec,
};

/// One instrument's TRUE state, in the workspace frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ToolState {
    /// The tool frame (origin on the jaw hinge, z along the jaws).
    pub workspace_from_tool: Pose,
    /// The shaft's axis frame: origin at the shaft's distal end (the wrist pitch axis), z
    /// along the shaft toward the tool.
    pub workspace_from_shaft: Pose,
    /// The jaw angle the robot drives, rad.
    pub jaw_rad: f64,
}

/// What can be held.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum ObjectKind {
    /// The rigid suture needle.
    Needle,
    /// The tissue flap.
    Tissue,
    /// The suture thread.
    Thread,
}

/// A shape to draw, in its own frame.
#[derive(Debug, Clone, PartialEq)]
pub enum VisualShape {
    /// A box centred on its frame.
    Box {
        /// Half extents along x, y, z, m.
        half_extents_m: [f64; 3],
    },
    /// A capsule along z, centred on its frame.
    Capsule {
        /// Half the length of its axis, m.
        half_height_m: f64,
        /// Radius, m.
        radius_m: f64,
    },
    /// A cylinder along z, centred on its frame.
    Cylinder {
        /// Half its length, m.
        half_height_m: f64,
        /// Radius, m.
        radius_m: f64,
    },
    /// A ball centred on its frame.
    Sphere {
        /// Radius, m.
        radius_m: f64,
    },
    /// A needle: the arc of `radius_m` in the frame's xy plane about its origin, from angle 0
    /// (swaged end) to `arc_rad` (point), turning about +z.
    NeedleArc {
        /// Arc radius, m.
        radius_m: f64,
        /// Arc angle, rad.
        arc_rad: f64,
        /// Wire radius, m.
        wire_radius_m: f64,
    },
    /// A tube through `points` (the frame is the identity: points are in the workspace).
    Rope {
        /// Centre line, workspace, m.
        points: Vec<[f64; 3]>,
        /// Radius, m.
        radius_m: f64,
    },
    /// The tissue's top surface as an `nx` × `ny` grid of workspace points, index `j·nx + i`
    /// (the frame is the identity).
    Surface {
        /// Points along the first grid direction.
        nx: usize,
        /// Points along the second grid direction.
        ny: usize,
        /// Grid points, workspace, m.
        points: Vec<[f64; 3]>,
    },
}

/// What a visual is made of.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum MaterialKind {
    /// The table top.
    Table,
    /// The rigid training pad.
    Pad,
    /// The tissue flap.
    Tissue,
    /// An instrument shaft or wrist.
    ToolShaft,
    /// An instrument jaw.
    ToolJaw,
    /// The needle.
    Needle,
    /// The thread.
    Thread,
    /// The thread's anchor in the pad.
    Anchor,
}

/// One thing to draw.
#[derive(Debug, Clone, PartialEq)]
pub struct Visual {
    /// Its shape in its own frame.
    pub shape: VisualShape,
    /// Its frame in the workspace.
    pub workspace_from_visual: Pose,
    /// What it is made of.
    pub material: MaterialKind,
}

/// A change of grasp, as the physics saw it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GraspChange {
    /// Both faces closed on the object.
    Grasped,
    /// The jaw opened.
    Released,
    /// The object was pulled out of the closed jaws.
    Slipped,
}

/// One grasp event.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GraspEvent {
    /// Scene time, s.
    pub time_s: f64,
    /// The instrument.
    pub arm: ArmId,
    /// The object.
    pub object: ObjectKind,
    /// What happened.
    pub change: GraspChange,
}

/// How a grasp holds its object.
#[derive(Debug, Clone)]
enum Hold {
    /// A fixed joint from the tool body to the needle.
    Rigid {
        joint: ImpulseJointHandle,
        tool_from_object: Pose,
    },
    /// XPBD attachments: `(id, particle, point in the tool frame)`.
    Particles(Vec<(AttachmentId, usize, Point3<f64>)>),
}

#[derive(Debug, Clone)]
struct Grasp {
    object: ObjectKind,
    /// The jaw cannot close past this angle while holding.
    blocked_rad: f64,
    hold: Hold,
}

/// One instrument's bodies and state.
#[derive(Debug, Clone)]
struct Arm {
    /// Kinematic body on the tool frame, no collider: what grasp joints attach to.
    tool: RigidBodyHandle,
    jaws: [RigidBodyHandle; 2],
    wrist: RigidBodyHandle,
    shaft: RigidBodyHandle,
    wrist_collider: ColliderHandle,
    shaft_collider: ColliderHandle,
    /// The last tool state given, if any.
    state: Option<ToolState>,
    /// The parts as last placed.
    pose: Option<InstrumentPose>,
    /// The parts at the last deformable step, for collider velocities.
    deformable_pose: Option<InstrumentPose>,
    grasp: Option<Grasp>,
}

/// The needle's rapier body.
#[derive(Debug, Clone)]
struct Needle {
    geometry: NeedleGeometry,
    body: RigidBodyHandle,
    collider: ColliderHandle,
    shape: SharedShape,
}

/// The tissue flap.
#[derive(Debug, Clone)]
struct Tissue {
    pad: TissuePad,
    spec: TissueSpec,
    /// The free corner a task grasps, particle index.
    corner: usize,
    /// Particle positions when the flap was laid down.
    rest: Vec<Point3<f64>>,
}

/// The thread.
#[derive(Debug, Clone)]
struct Thread {
    rope: Rope,
    spec: ThreadSpec,
    /// Where particle 0 is anchored in the pad.
    anchor: Point3<f64>,
}

const GROUP_STATIC: Group = Group::GROUP_1;
const GROUP_NEEDLE: Group = Group::GROUP_2;

fn arm_group(arm: ArmId) -> Group {
    match arm {
        ArmId::Psm1 => Group::GROUP_3,
        ArmId::Psm2 => Group::GROUP_4,
    }
}

fn groups(memberships: Group, filter: Group) -> InteractionGroups {
    InteractionGroups::new(memberships, filter, InteractionTestMode::And)
}

/// The physical scene of one task.
pub struct Scene {
    spec: SceneSpec,
    geometry: InstrumentGeometry,
    world: PhysicsWorld,
    arms: Bimanual<Arm>,
    needle: Option<Needle>,
    tissue: Option<Tissue>,
    thread: Option<Thread>,
    time_s: f64,
    deformable_elapsed_s: f64,
    problem: Option<String>,
    events: Vec<GraspEvent>,
}

/// A copy of the whole physical state, so that a move can be rehearsed on it (see
/// [`crate::tasks::ExpertObservation::simulator`]). Rapier's pipelines hold only per-step
/// scratch space and are made afresh; everything that carries state across steps (bodies,
/// colliders, joints, islands, broad and narrow phase with their contact caches) is cloned, so
/// the copy steps exactly as the original would.
impl Clone for Scene {
    fn clone(&self) -> Scene {
        let w = &self.world;
        let world = PhysicsWorld {
            gravity: w.gravity,
            integration_parameters: w.integration_parameters,
            islands: w.islands.clone(),
            broad_phase: w.broad_phase.clone(),
            narrow_phase: w.narrow_phase.clone(),
            bodies: w.bodies.clone(),
            colliders: w.colliders.clone(),
            impulse_joints: w.impulse_joints.clone(),
            multibody_joints: w.multibody_joints.clone(),
            soft_bodies: w.soft_bodies.clone(),
            ccd_solver: w.ccd_solver.clone(),
            ..PhysicsWorld::default()
        };
        Scene {
            spec: self.spec.clone(),
            geometry: self.geometry.clone(),
            world,
            arms: self.arms.clone(),
            needle: self.needle.clone(),
            tissue: self.tissue.clone(),
            thread: self.thread.clone(),
            time_s: self.time_s,
            deformable_elapsed_s: self.deformable_elapsed_s,
            problem: self.problem.clone(),
            events: self.events.clone(),
        }
    }
}

impl std::fmt::Debug for Scene {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Scene")
            .field("time_s", &self.time_s)
            .field("needle", &self.needle.is_some())
            .field("tissue", &self.tissue.is_some())
            .field("thread", &self.thread.is_some())
            .field(
                "held",
                &self
                    .arms
                    .as_ref()
                    .map(|_, a| a.grasp.as_ref().map(|g| g.object)),
            )
            .finish_non_exhaustive()
    }
}

impl Scene {
    /// The table, the pad and both instruments (placed on the first [`Scene::step`]); no
    /// object yet. `spec` must have passed [`Checker::scene`].
    pub fn new(spec: &SceneSpec) -> Scene {
        let mut world = PhysicsWorld::new();
        world.gravity = convert::vec3(0.0, 0.0, -spec.gravity_m_s2);
        let p = &mut world.integration_parameters;
        // Millimetre units (see `convert`): the objects are about one unit in size.
        p.length_unit = 1.0;
        p.num_solver_iterations = spec.physics.solver_iterations;
        p.dt = 0.001;

        let statics = groups(GROUP_STATIC, GROUP_NEEDLE);
        let t = &spec.table;
        world.insert_collider(
            ColliderBuilder::cuboid(
                convert::len(t.half_extents_m[0]),
                convert::len(t.half_extents_m[1]),
                convert::len(0.5 * t.thickness_m),
            )
            .translation(convert::vec3(0.0, 0.0, -0.5 * t.thickness_m))
            .friction(t.friction as f32)
            .collision_groups(statics),
            None,
        );
        let pad = &spec.pad;
        world.insert_collider(
            ColliderBuilder::cuboid(
                convert::len(0.5 * pad.size_m[0]),
                convert::len(0.5 * pad.size_m[1]),
                convert::len(0.5 * pad.size_m[2]),
            )
            .translation(convert::vec3(
                pad.center_m[0],
                pad.center_m[1],
                0.5 * pad.size_m[2],
            ))
            .friction(pad.friction as f32)
            .collision_groups(statics),
            None,
        );

        let geometry = InstrumentGeometry::new(&spec.instrument);
        let arms = Bimanual::new(ArmId::Psm1, ArmId::Psm2)
            .map(|_, arm| Self::insert_arm(&mut world, &geometry, arm));
        Scene {
            spec: spec.clone(),
            geometry,
            world,
            arms,
            needle: None,
            tissue: None,
            thread: None,
            time_s: 0.0,
            deformable_elapsed_s: 0.0,
            problem: None,
            events: Vec::new(),
        }
    }

    fn insert_arm(world: &mut PhysicsWorld, geometry: &InstrumentGeometry, arm: ArmId) -> Arm {
        let ins = &geometry.spec;
        let group = groups(arm_group(arm), GROUP_NEEDLE);
        let kinematic = || RigidBodyBuilder::kinematic_position_based().can_sleep(false);
        let tool = world.insert_body(kinematic());
        let half = geometry.jaw_half_extents_m();
        let jaws = Jaw::BOTH.map(|jaw| {
            let body = world.insert_body(kinematic());
            world.insert_collider(
                ColliderBuilder::cuboid(
                    convert::len(half.x),
                    convert::len(half.y),
                    convert::len(half.z),
                )
                .position(to_rapier(&geometry.jaw_from_box(jaw)))
                .friction(ins.jaw_friction as f32)
                .density(0.0)
                .collision_groups(group),
                Some(body),
            );
            body
        });
        let wrist = world.insert_body(kinematic());
        let wrist_collider = world.insert_collider(
            ColliderBuilder::capsule_z(1.0, convert::len(ins.wrist_radius_m))
                .friction(ins.jaw_friction as f32)
                .density(0.0)
                .collision_groups(group),
            Some(wrist),
        );
        let shaft = world.insert_body(kinematic());
        let shaft_collider = world.insert_collider(
            ColliderBuilder::capsule_z(
                convert::len(0.5 * ins.shaft_length_m),
                convert::len(ins.shaft_radius_m),
            )
            .friction(ins.jaw_friction as f32)
            .density(0.0)
            .collision_groups(group),
            Some(shaft),
        );
        Arm {
            tool,
            jaws,
            wrist,
            shaft,
            wrist_collider,
            shaft_collider,
            state: None,
            pose: None,
            deformable_pose: None,
            grasp: None,
        }
    }

    /// Adds the rigid needle at `workspace_from_needle` (see [`NeedleGeometry`] for its
    /// frame), at rest. `spec` must have passed [`Checker::needle`].
    pub fn add_needle(&mut self, spec: &NeedleSpec, workspace_from_needle: &Pose) {
        let geometry = NeedleGeometry::new(spec);
        let shape = geometry.shape(spec.segments);
        let body = self.world.insert_body(
            RigidBodyBuilder::dynamic()
                .pose(to_rapier(workspace_from_needle))
                .linear_damping(0.5)
                .angular_damping(0.5)
                .can_sleep(false),
        );
        let filter = GROUP_STATIC | arm_group(ArmId::Psm1) | arm_group(ArmId::Psm2);
        let collider = self.world.insert_collider(
            ColliderBuilder::new(shape.clone())
                .mass(spec.mass_kg as f32)
                .friction(spec.friction as f32)
                .collision_groups(groups(GROUP_NEEDLE, filter)),
            Some(body),
        );
        self.needle = Some(Needle {
            geometry,
            body,
            collider,
            shape,
        });
    }

    /// Adds the tissue flap centred at `workspace_from_tissue` (its sheet is that frame's xy
    /// plane, +z up), with the edge at local +y glued to the pad; the corner at local (−x, −y)
    /// is the one tasks grasp.
    pub fn add_tissue(
        &mut self,
        spec: &TissueSpec,
        workspace_from_tissue: &Pose,
    ) -> Result<(), SceneError> {
        let params = TissueParams {
            world_from_pad: *workspace_from_tissue,
            size_m: Vector2::new(spec.size_m[0], spec.size_m[1]),
            grid: (spec.grid[0], spec.grid[1]),
            thickness_m: spec.thickness_m,
            density_kg_m3: spec.density_kg_m3,
            stretch_compliance: spec.stretch_compliance,
            shear_compliance: spec.shear_compliance,
            bend_compliance: spec.bend_compliance,
            damping: spec.damping,
            substeps: spec.substeps,
            pinned_edges: vec![PadEdge::MaxY],
            attachment_compliance: 1e-6,
        };
        let pad = TissuePad::new(params).map_err(|e| SceneError::Build(format!("tissue: {e}")))?;
        let corner = pad.corner_indices()[0];
        let rest = pad.positions().to_vec();
        self.tissue = Some(Tissue {
            pad,
            spec: spec.clone(),
            corner,
            rest,
        });
        Ok(())
    }

    /// Adds the thread along `points` (workspace), its first point anchored where it is.
    pub fn add_thread(
        &mut self,
        spec: &ThreadSpec,
        points: &[Point3<f64>],
    ) -> Result<(), SceneError> {
        let params = RopeParams {
            stretch_compliance: spec.stretch_compliance,
            bend_compliance: spec.bend_compliance,
            damping: spec.damping,
            substeps: spec.substeps,
            self_collision: true,
            friction: spec.self_friction,
            mass_per_m: spec.mass_per_m,
            segment_per_radius: spec.segment_per_radius,
            attachment_compliance: 1e-6,
            tethers: true,
        };
        let build = |e: srt_xpbd::XpbdError| SceneError::Build(format!("thread: {e}"));
        let mut rope = Rope::new(points, spec.radius_m, params).map_err(build)?;
        let anchor = rope.positions()[0];
        rope.set_anchor(0, Some(anchor)).map_err(build)?;
        self.thread = Some(Thread {
            rope,
            spec: spec.clone(),
            anchor,
        });
        Ok(())
    }

    /// Restarts the scene's clock and clears its grasp events (after settling).
    pub fn restart_clock(&mut self) {
        self.time_s = 0.0;
        self.events.clear();
    }

    /// Marks the scene as broken (a build step failed): success checks report it.
    pub fn set_problem(&mut self, problem: String) {
        self.problem = Some(problem);
    }

    /// Why the scene could not be built as specified, if it could not.
    pub fn problem(&self) -> Option<&str> {
        self.problem.as_deref()
    }

    /// The scene's spec.
    pub fn spec(&self) -> &SceneSpec {
        &self.spec
    }

    /// The instruments' geometry.
    pub fn instrument(&self) -> &InstrumentGeometry {
        &self.geometry
    }

    /// Simulated time, s.
    pub fn time_s(&self) -> f64 {
        self.time_s
    }

    /// Height of the pad's top, m.
    pub fn pad_top_m(&self) -> f64 {
        self.spec.pad.top_m()
    }

    /// Advances by `dt_s` with the instruments at `tools` (TRUE, workspace frame) at the end
    /// of the step.
    pub fn step(&mut self, dt_s: f64, tools: &Bimanual<ToolState>) {
        if !(dt_s > 0.0) || !dt_s.is_finite() {
            return;
        }
        for arm in ArmId::ALL {
            self.update_arm(arm, tools.get(arm), dt_s);
        }
        self.world.integration_parameters.dt = dt_s as f32;
        self.world.step();
        self.check_needle_slip();
        self.deformable_elapsed_s += dt_s;
        if self.deformable_elapsed_s >= self.spec.physics.deformable_step_s * (1.0 - 1e-9) {
            let elapsed = self.deformable_elapsed_s;
            self.deformable_elapsed_s = 0.0;
            self.step_deformables(elapsed);
        }
        self.time_s += dt_s;
    }

    /// Releases, grasps and moves one instrument.
    fn update_arm(&mut self, arm: ArmId, tool: &ToolState, dt_s: f64) {
        let margin = self.spec.grasp.release_margin_rad;
        let previous = self.arms.get(arm).state;
        if let Some(g) = &self.arms.get(arm).grasp
            && tool.jaw_rad > g.blocked_rad + margin
        {
            self.release(arm, GraspChange::Released);
        }
        let effective = match &self.arms.get(arm).grasp {
            Some(g) => tool.jaw_rad.max(g.blocked_rad),
            None => tool.jaw_rad,
        };
        let pose = self.geometry.pose(
            &tool.workspace_from_tool,
            &tool.workspace_from_shaft,
            effective,
        );
        let closing = previous.is_some_and(|p| tool.jaw_rad < p.jaw_rad - 1e-9);
        if closing && self.arms.get(arm).grasp.is_none() {
            self.try_grasp(arm, &pose);
        }
        let teleport = previous.is_none();
        self.place_arm(arm, &pose, teleport);
        let slot = self.arms.get_mut(arm);
        slot.state = Some(*tool);
        slot.pose = Some(pose);
        if teleport {
            slot.deformable_pose = Some(pose);
        }
        let _ = dt_s;
    }

    /// Moves the instrument's kinematic bodies to `pose` over the next step (or at once).
    fn place_arm(&mut self, arm: ArmId, pose: &InstrumentPose, teleport: bool) {
        let a = self.arms.get(arm).clone();
        let (wrist_pose, wrist_half) = InstrumentPose::segment_pose(&pose.wrist.0, &pose.wrist.1);
        let (shaft_pose, _) = InstrumentPose::segment_pose(&pose.shaft.0, &pose.shaft.1);
        let targets = [
            (a.tool, pose.workspace_from_tool),
            (a.jaws[0], pose.workspace_from_jaw[0]),
            (a.jaws[1], pose.workspace_from_jaw[1]),
            (a.wrist, wrist_pose),
            (a.shaft, shaft_pose),
        ];
        for (handle, target) in targets {
            let body = &mut self.world.bodies[handle];
            if teleport {
                body.set_position(to_rapier(&target), true);
            } else {
                body.set_next_kinematic_position(to_rapier(&target));
            }
        }
        // The wrist's length changes with the wrist angles.
        let radius = convert::len(self.spec.instrument.wrist_radius_m);
        if let Some(c) = self.world.colliders.get_mut(a.wrist_collider) {
            c.set_shape(SharedShape::capsule_z(
                convert::len(wrist_half.max(1e-5)),
                radius,
            ));
        }
        let _ = a.shaft_collider;
    }

    /// Looks for an object pinched between both gripping faces and holds it.
    fn try_grasp(&mut self, arm: ArmId, pose: &InstrumentPose) {
        let tolerance = self.spec.grasp.touch_tolerance_m;
        if let Some(needle) = &self.needle {
            let needle_pose = *self.world.bodies[needle.body].position();
            let faces = self.needle_face_distances(pose);
            let touches = |jaw: Jaw| faces[jaw.index()].is_some_and(|d| d <= tolerance);
            if touches(Jaw::A) && touches(Jaw::B) {
                let workspace_from_needle = from_rapier(&needle_pose);
                let tool_from_object = pose.workspace_from_tool.inverse() * workspace_from_needle;
                let body = needle.body;
                let joint = FixedJointBuilder::new()
                    .local_frame1(to_rapier(&tool_from_object))
                    .local_frame2(rapier3d::math::Pose::IDENTITY)
                    .contacts_enabled(false);
                let tool_body = self.arms.get(arm).tool;
                let joint = self
                    .world
                    .impulse_joints
                    .insert(tool_body, body, joint, true);
                self.events.push(GraspEvent {
                    time_s: self.time_s,
                    arm,
                    object: ObjectKind::Needle,
                    change: GraspChange::Grasped,
                });
                self.arms.get_mut(arm).grasp = Some(Grasp {
                    object: ObjectKind::Needle,
                    blocked_rad: pose.jaw_rad,
                    hold: Hold::Rigid {
                        joint,
                        tool_from_object,
                    },
                });
                self.update_needle_groups();
                return;
            }
        }
        let particles: Option<(ObjectKind, Vec<Point3<f64>>, f64, f64)> =
            if let Some(t) = &self.tissue {
                let (dx, dy) = t.pad.spacing_m();
                Some((
                    ObjectKind::Tissue,
                    t.pad.positions().to_vec(),
                    0.5 * t.spec.thickness_m,
                    dx.max(dy),
                ))
            } else {
                self.thread.as_ref().map(|t| {
                    (
                        ObjectKind::Thread,
                        t.rope.positions().to_vec(),
                        t.rope.radius_m(),
                        t.rope.segment_length_m(),
                    )
                })
            };
        let Some((object, points, radius, spacing)) = particles else {
            return;
        };
        if self.holder_of(object).is_some() && object == ObjectKind::Tissue {
            // One hand lifts the flap; a second grasp of the same sheet is not modelled.
            return;
        }
        let touching = |jaw: Jaw| -> Vec<usize> {
            points
                .iter()
                .enumerate()
                .filter(|(_, p)| self.geometry.touches_face(pose, jaw, p, radius, tolerance))
                .map(|(i, _)| i)
                .collect()
        };
        let (on_a, on_b) = (touching(Jaw::A), touching(Jaw::B));
        let reach = 2.0 * radius + 2.0 * spacing;
        let pinched = on_a.iter().any(|i| {
            on_b.iter()
                .any(|j| (points[*i] - points[*j]).norm() <= reach)
        });
        if !pinched {
            return;
        }
        // Hold what lies between the faces, nearest the jaws' middle first.
        let middle = pose.workspace_from_tool
            * Point3::new(0.0, 0.0, 0.5 * self.spec.instrument.jaw_length_m);
        let mut inside: Vec<usize> = (0..points.len())
            .filter(|i| self.geometry.between_faces(pose, &points[*i], radius))
            .collect();
        for i in on_a.iter().chain(&on_b) {
            if !inside.contains(i) {
                inside.push(*i);
            }
        }
        inside.sort_by(|a, b| {
            (points[*a] - middle)
                .norm()
                .total_cmp(&(points[*b] - middle).norm())
                .then(a.cmp(b))
        });
        inside.truncate(6);
        let tool_from_workspace = pose.workspace_from_tool.inverse();
        let base = 1000 * arm.index() as u32;
        let mut held = Vec::new();
        for (k, i) in inside.iter().enumerate() {
            let id = AttachmentId(base + k as u32);
            let local = tool_from_workspace * points[*i];
            let ok = match object {
                ObjectKind::Tissue => self
                    .tissue
                    .as_mut()
                    .map(|t| t.pad.attach(id, *i, points[*i]).is_ok()),
                ObjectKind::Thread => self
                    .thread
                    .as_mut()
                    .map(|t| t.rope.attach(id, *i, points[*i]).is_ok()),
                ObjectKind::Needle => None,
            };
            if ok == Some(true) {
                held.push((id, *i, local));
            }
        }
        if !held.is_empty() {
            self.events.push(GraspEvent {
                time_s: self.time_s,
                arm,
                object,
                change: GraspChange::Grasped,
            });
            self.arms.get_mut(arm).grasp = Some(Grasp {
                object,
                blocked_rad: pose.jaw_rad,
                hold: Hold::Particles(held),
            });
        }
    }

    /// For each jaw (A, B) at `pose`: the distance from its gripping face to the needle, if the
    /// needle is within the touch tolerance and on the gripping side.
    pub fn needle_face_distances(&self, pose: &InstrumentPose) -> [Option<f64>; 2] {
        let Some(needle) = &self.needle else {
            return [None, None];
        };
        let tolerance = self.spec.grasp.touch_tolerance_m;
        let needle_pose = *self.world.bodies[needle.body].position();
        let half = self.geometry.jaw_half_extents_m();
        let cuboid = Cuboid::new(convert::vec3(half.x, half.y, half.z));
        Jaw::BOTH.map(|jaw| {
            let box_pose = to_rapier(&pose.workspace_from_jaw_box[jaw.index()]);
            let face =
                pose.workspace_from_jaw[jaw.index()].rotation * (Vector3::y() * jaw.face_sign());
            match query::contact(
                &box_pose,
                &cuboid,
                &needle_pose,
                needle.shape.as_ref(),
                convert::len(2.0 * tolerance),
            ) {
                Ok(Some(c)) if convert::dir_from_rapier(c.normal1).dot(&face) > 0.5 => {
                    Some(f64::from(c.dist) / convert::UNITS_PER_M)
                }
                _ => None,
            }
        })
    }

    /// Lets go of whatever `arm` holds.
    fn release(&mut self, arm: ArmId, change: GraspChange) {
        let Some(grasp) = self.arms.get_mut(arm).grasp.take() else {
            return;
        };
        self.events.push(GraspEvent {
            time_s: self.time_s,
            arm,
            object: grasp.object,
            change,
        });
        match grasp.hold {
            Hold::Rigid { joint, .. } => {
                self.world.impulse_joints.remove(joint, true);
                self.update_needle_groups();
            }
            Hold::Particles(list) => {
                for (id, _, _) in list {
                    if let Some(t) = self.tissue.as_mut() {
                        t.pad.detach(id);
                    }
                    if let Some(t) = self.thread.as_mut() {
                        t.rope.detach(id);
                    }
                }
            }
        }
    }

    /// The held needle ignores the instruments holding it (their faces rest on it).
    fn update_needle_groups(&mut self) {
        let Some(needle) = &self.needle else {
            return;
        };
        let mut filter = GROUP_STATIC;
        for arm in ArmId::ALL {
            let holds = self
                .arms
                .get(arm)
                .grasp
                .as_ref()
                .is_some_and(|g| g.object == ObjectKind::Needle);
            if !holds {
                filter |= arm_group(arm);
            }
        }
        if let Some(c) = self.world.colliders.get_mut(needle.collider) {
            c.set_collision_groups(groups(GROUP_NEEDLE, filter));
        }
    }

    /// A needle pulled out of the jaws (the other hand moved away with it) slips.
    fn check_needle_slip(&mut self) {
        let Some(needle) = &self.needle else {
            return;
        };
        let workspace_from_needle = from_rapier(self.world.bodies[needle.body].position());
        let slip = self.spec.grasp.slip_distance_m;
        for arm in ArmId::ALL {
            let a = self.arms.get(arm);
            let (Some(g), Some(pose)) = (&a.grasp, &a.pose) else {
                continue;
            };
            if let Hold::Rigid {
                tool_from_object, ..
            } = &g.hold
            {
                let expected = pose.workspace_from_tool * tool_from_object;
                let moved =
                    (expected.translation.vector - workspace_from_needle.translation.vector).norm();
                let turned = expected.rotation.angle_to(&workspace_from_needle.rotation);
                if moved > slip || turned > 0.5 {
                    self.release(arm, GraspChange::Slipped);
                }
            }
        }
    }

    /// The kinematic colliders the deformables meet, moving over the last `elapsed_s`.
    ///
    /// Instrument parts farther than a few millimetres from `bounds` (the deformable's box)
    /// are left out: they cannot touch it within the step, and each costs a test per particle
    /// per substep.
    fn deformable_colliders(
        &self,
        elapsed_s: f64,
        pad_friction: f64,
        bounds: &(Point3<f64>, Point3<f64>),
    ) -> Vec<Collider> {
        let margin = 0.003;
        let near = |lo: Vector3<f64>, hi: Vector3<f64>| {
            (0..3).all(|k| lo[k] - margin <= bounds.1[k] && hi[k] + margin >= bounds.0[k])
        };
        let mut out =
            vec![Collider::plane(Vector3::z(), 0.0).with_friction(self.spec.table.friction)];
        let pad = &self.spec.pad;
        out.push(
            Collider::cuboid(
                Pose::translation(pad.center_m[0], pad.center_m[1], 0.5 * pad.size_m[2]),
                Vector3::new(
                    0.5 * pad.size_m[0],
                    0.5 * pad.size_m[1],
                    0.5 * pad.size_m[2],
                ),
            )
            .with_friction(pad_friction),
        );
        if let Some(t) = &self.thread
            && t.spec.anchor_height_m > 0.0
        {
            // The mound the thread comes out of, its top just below the anchor.
            let top = t.anchor - Vector3::z() * (t.spec.anchor_radius_m + t.spec.radius_m);
            let bottom = Point3::new(t.anchor.x, t.anchor.y, self.spec.pad.top_m());
            if top.z > bottom.z {
                out.push(
                    Collider::capsule(bottom, top, t.spec.anchor_radius_m)
                        .with_friction(pad_friction),
                );
            }
        }
        let ins = &self.spec.instrument;
        let friction = ins.deformable_friction;
        let half = self.geometry.jaw_half_extents_m();
        for arm in ArmId::ALL {
            let a = self.arms.get(arm);
            let Some(now) = &a.pose else {
                continue;
            };
            let before = a.deformable_pose.as_ref().unwrap_or(now);
            let motion = |from: &Pose, to: &Pose| -> (Vector3<f64>, Vector3<f64>) {
                let v = (to.translation.vector - from.translation.vector) / elapsed_s;
                let w = (to.rotation * from.rotation.inverse()).scaled_axis() / elapsed_s;
                (v, w)
            };
            for j in 0..2 {
                let c = now.workspace_from_jaw_box[j].translation.vector;
                let reach = Vector3::repeat(half.norm());
                if !near(c - reach, c + reach) {
                    continue;
                }
                let (v, w) = motion(
                    &before.workspace_from_jaw_box[j],
                    &now.workspace_from_jaw_box[j],
                );
                out.push(
                    Collider::cuboid(now.workspace_from_jaw_box[j], half)
                        .with_velocity(v)
                        .with_angular_velocity(w)
                        .with_friction(friction),
                );
            }
            for (seg_now, seg_before, radius) in [
                (now.wrist, before.wrist, ins.wrist_radius_m),
                (now.shaft, before.shaft, ins.shaft_radius_m),
            ] {
                let r = Vector3::repeat(radius);
                if !near(
                    seg_now.0.coords.inf(&seg_now.1.coords) - r,
                    seg_now.0.coords.sup(&seg_now.1.coords) + r,
                ) {
                    continue;
                }
                let (p_now, _) = InstrumentPose::segment_pose(&seg_now.0, &seg_now.1);
                let (p_before, _) = InstrumentPose::segment_pose(&seg_before.0, &seg_before.1);
                let (v, w) = motion(&p_before, &p_now);
                out.push(
                    Collider::capsule(seg_now.0, seg_now.1, radius)
                        .with_velocity(v)
                        .with_angular_velocity(w)
                        .with_friction(friction),
                );
            }
        }
        out
    }

    /// Advances the tissue and the thread by `elapsed_s`.
    fn step_deformables(&mut self, elapsed_s: f64) {
        let gravity = Vector3::new(0.0, 0.0, -self.spec.gravity_m_s2);
        // Grasp attachments follow the jaws.
        let mut targets: Vec<(ArmId, AttachmentId, Point3<f64>)> = Vec::new();
        for arm in ArmId::ALL {
            let a = self.arms.get(arm);
            if let (Some(g), Some(pose)) = (&a.grasp, &a.pose)
                && let Hold::Particles(list) = &g.hold
            {
                for (id, _, local) in list {
                    targets.push((arm, *id, pose.workspace_from_tool * local));
                }
            }
        }
        if self.tissue.is_some() {
            let friction = self.tissue.as_ref().map_or(0.5, |t| t.spec.friction);
            let bounds = self.tissue.as_ref().map_or_else(
                || (Point3::origin(), Point3::origin()),
                |t| bounds_of(t.pad.positions(), 0.5 * t.spec.thickness_m),
            );
            let colliders = self.deformable_colliders(elapsed_s, friction, &bounds);
            if let Some(t) = self.tissue.as_mut() {
                for (_, id, target) in &targets {
                    let _ = t.pad.move_attachment(*id, *target);
                }
                if let Err(e) = t.pad.step(elapsed_s, gravity, &colliders) {
                    self.problem = Some(format!("tissue step: {e}"));
                }
            }
        }
        if self.thread.is_some() {
            let friction = self.thread.as_ref().map_or(0.5, |t| t.spec.friction);
            let bounds = self.thread.as_ref().map_or_else(
                || (Point3::origin(), Point3::origin()),
                |t| bounds_of(t.rope.positions(), t.rope.radius_m()),
            );
            let colliders = self.deformable_colliders(elapsed_s, friction, &bounds);
            if let Some(t) = self.thread.as_mut() {
                for (_, id, target) in &targets {
                    let _ = t.rope.move_attachment(*id, *target);
                }
                if let Err(e) = t.rope.step(elapsed_s, gravity, &colliders) {
                    self.problem = Some(format!("thread step: {e}"));
                }
            }
        }
        // Held points dragged too far from the jaws slip out.
        let slip = self.spec.grasp.slip_distance_m;
        for arm in ArmId::ALL {
            let a = self.arms.get(arm);
            let (Some(g), Some(pose)) = (&a.grasp, &a.pose) else {
                continue;
            };
            let Hold::Particles(list) = &g.hold else {
                continue;
            };
            let positions = match g.object {
                ObjectKind::Tissue => self.tissue.as_ref().map(|t| t.pad.positions()),
                ObjectKind::Thread => self.thread.as_ref().map(|t| t.rope.positions()),
                ObjectKind::Needle => None,
            };
            let Some(positions) = positions else {
                continue;
            };
            let all_slipped = list.iter().all(|(_, i, local)| {
                (positions[*i] - pose.workspace_from_tool * local).norm() > slip
            });
            if all_slipped {
                self.release(arm, GraspChange::Slipped);
            }
        }
        for arm in ArmId::ALL {
            let a = self.arms.get_mut(arm);
            a.deformable_pose = a.pose;
        }
    }

    /// What `arm` holds.
    pub fn held_by(&self, arm: ArmId) -> Option<ObjectKind> {
        self.arms.get(arm).grasp.as_ref().map(|g| g.object)
    }

    /// The arm holding `object` (PSM1 first if both do).
    pub fn holder_of(&self, object: ObjectKind) -> Option<ArmId> {
        ArmId::ALL
            .into_iter()
            .find(|a| self.held_by(*a) == Some(object))
    }

    /// Every grasp, release and slip so far, in order.
    pub fn grasp_events(&self) -> &[GraspEvent] {
        &self.events
    }

    /// The first arm that ever grasped `object`.
    pub fn first_holder(&self, object: ObjectKind) -> Option<ArmId> {
        self.events
            .iter()
            .find(|e| e.object == object && e.change == GraspChange::Grasped)
            .map(|e| e.arm)
    }

    /// While `arm` holds something: the angle its jaw cannot close past, rad.
    pub fn jaw_blocked_rad(&self, arm: ArmId) -> Option<f64> {
        self.arms.get(arm).grasp.as_ref().map(|g| g.blocked_rad)
    }

    /// The jaw angle the instrument is at (the commanded one, or the blocked one), rad.
    pub fn jaw_rad(&self, arm: ArmId) -> Option<f64> {
        self.arms.get(arm).pose.map(|p| p.jaw_rad)
    }

    /// Where `arm`'s parts are now.
    pub fn instrument_pose(&self, arm: ArmId) -> Option<&InstrumentPose> {
        self.arms.get(arm).pose.as_ref()
    }

    /// The particles `arm` holds (tissue or thread indices).
    pub fn held_particles(&self, arm: ArmId) -> Vec<usize> {
        match self.arms.get(arm).grasp.as_ref().map(|g| &g.hold) {
            Some(Hold::Particles(list)) => list.iter().map(|(_, i, _)| *i).collect(),
            _ => Vec::new(),
        }
    }

    /// The needle's geometry and pose, if there is one.
    pub fn needle(&self) -> Option<(&NeedleGeometry, Pose)> {
        self.needle.as_ref().map(|n| {
            (
                &n.geometry,
                from_rapier(self.world.bodies[n.body].position()),
            )
        })
    }

    /// The needle's linear velocity, m/s.
    pub fn needle_velocity_m_s(&self) -> Option<Vector3<f64>> {
        self.needle
            .as_ref()
            .map(|n| convert::vec_from_rapier(self.world.bodies[n.body].linvel()))
    }

    /// The tissue flap, if there is one.
    pub fn tissue(&self) -> Option<&TissuePad> {
        self.tissue.as_ref().map(|t| &t.pad)
    }

    /// The tissue corner tasks grasp: its particle index and its position when laid down.
    pub fn tissue_corner(&self) -> Option<(usize, Point3<f64>)> {
        self.tissue.as_ref().map(|t| (t.corner, t.rest[t.corner]))
    }

    /// The thread, if there is one.
    pub fn thread(&self) -> Option<&Rope> {
        self.thread.as_ref().map(|t| &t.rope)
    }

    /// Where the thread is anchored.
    pub fn thread_anchor(&self) -> Option<Point3<f64>> {
        self.thread.as_ref().map(|t| t.anchor)
    }

    /// Replaces the thread's shape (same particle count), at rest; for tests of the knot
    /// check. Grasps of the thread are released.
    pub fn set_thread_points(&mut self, points: &[Point3<f64>]) -> Result<(), SceneError> {
        for arm in ArmId::ALL {
            if self.held_by(arm) == Some(ObjectKind::Thread) {
                self.release(arm, GraspChange::Released);
            }
        }
        let Some(t) = self.thread.as_mut() else {
            return Err(SceneError::Build("the scene has no thread".to_owned()));
        };
        t.rope
            .set_positions(points)
            .map_err(|e| SceneError::Build(format!("thread: {e}")))?;
        t.anchor = points[0];
        t.rope
            .set_anchor(0, Some(points[0]))
            .map_err(|e| SceneError::Build(format!("thread: {e}")))
    }

    /// Everything to draw, in the workspace frame.
    pub fn visuals(&self) -> Vec<Visual> {
        let mut out = Vec::new();
        let t = &self.spec.table;
        out.push(Visual {
            shape: VisualShape::Box {
                half_extents_m: [
                    t.half_extents_m[0],
                    t.half_extents_m[1],
                    0.5 * t.thickness_m,
                ],
            },
            workspace_from_visual: Pose::translation(0.0, 0.0, -0.5 * t.thickness_m),
            material: MaterialKind::Table,
        });
        let pad = &self.spec.pad;
        out.push(Visual {
            shape: VisualShape::Box {
                half_extents_m: [
                    0.5 * pad.size_m[0],
                    0.5 * pad.size_m[1],
                    0.5 * pad.size_m[2],
                ],
            },
            workspace_from_visual: Pose::translation(
                pad.center_m[0],
                pad.center_m[1],
                0.5 * pad.size_m[2],
            ),
            material: MaterialKind::Pad,
        });
        if let Some((geometry, pose)) = self.needle() {
            out.push(Visual {
                shape: VisualShape::NeedleArc {
                    radius_m: geometry.radius_m,
                    arc_rad: geometry.arc_rad,
                    wire_radius_m: geometry.wire_radius_m,
                },
                workspace_from_visual: pose,
                material: MaterialKind::Needle,
            });
        }
        if let Some(t) = &self.tissue {
            let (nx, ny) = t.pad.grid_dims();
            out.push(Visual {
                shape: VisualShape::Surface {
                    nx,
                    ny,
                    points: top_surface(t.pad.positions(), nx, ny, 0.5 * t.spec.thickness_m),
                },
                workspace_from_visual: Pose::identity(),
                material: MaterialKind::Tissue,
            });
        }
        if let Some(t) = &self.thread {
            out.push(Visual {
                shape: VisualShape::Rope {
                    points: t.rope.positions().iter().map(|p| [p.x, p.y, p.z]).collect(),
                    radius_m: t.rope.radius_m(),
                },
                workspace_from_visual: Pose::identity(),
                material: MaterialKind::Thread,
            });
            let pad_top = self.spec.pad.top_m();
            let height = (t.anchor.z - pad_top).max(t.rope.radius_m());
            out.push(Visual {
                shape: VisualShape::Cylinder {
                    half_height_m: 0.5 * height,
                    radius_m: t.spec.anchor_radius_m.max(2.0 * t.rope.radius_m()),
                },
                workspace_from_visual: Pose::translation(
                    t.anchor.x,
                    t.anchor.y,
                    pad_top + 0.5 * height,
                ),
                material: MaterialKind::Anchor,
            });
        }
        let ins = &self.spec.instrument;
        let half = self.geometry.jaw_half_extents_m();
        for arm in ArmId::ALL {
            let Some(pose) = &self.arms.get(arm).pose else {
                continue;
            };
            let (shaft, shaft_half) = InstrumentPose::segment_pose(&pose.shaft.0, &pose.shaft.1);
            out.push(Visual {
                shape: VisualShape::Cylinder {
                    half_height_m: shaft_half,
                    radius_m: ins.shaft_radius_m,
                },
                workspace_from_visual: shaft,
                material: MaterialKind::ToolShaft,
            });
            let (wrist, wrist_half) = InstrumentPose::segment_pose(&pose.wrist.0, &pose.wrist.1);
            out.push(Visual {
                shape: VisualShape::Capsule {
                    half_height_m: wrist_half,
                    radius_m: ins.wrist_radius_m,
                },
                workspace_from_visual: wrist,
                material: MaterialKind::ToolShaft,
            });
            for b in &pose.workspace_from_jaw_box {
                out.push(Visual {
                    shape: VisualShape::Box {
                        half_extents_m: [half.x, half.y, half.z],
                    },
                    workspace_from_visual: *b,
                    material: MaterialKind::ToolJaw,
                });
            }
        }
        out
    }
}

/// The box around `points` grown by `radius_m`.
fn bounds_of(points: &[Point3<f64>], radius_m: f64) -> (Point3<f64>, Point3<f64>) {
    let mut lo = Vector3::repeat(f64::INFINITY);
    let mut hi = Vector3::repeat(f64::NEG_INFINITY);
    for p in points {
        lo = lo.inf(&p.coords);
        hi = hi.sup(&p.coords);
    }
    let r = Vector3::repeat(radius_m);
    (Point3::from(lo - r), Point3::from(hi + r))
}

/// The sheet's top surface: each particle moved half a thickness along the local normal.
fn top_surface(
    points: &[Point3<f64>],
    nx: usize,
    ny: usize,
    half_thickness_m: f64,
) -> Vec<[f64; 3]> {
    let at = |i: usize, j: usize| points[j * nx + i];
    let mut out = Vec::with_capacity(points.len());
    for j in 0..ny {
        for i in 0..nx {
            let du = at((i + 1).min(nx - 1), j) - at(i.saturating_sub(1), j);
            let dv = at(i, (j + 1).min(ny - 1)) - at(i, j.saturating_sub(1));
            let n = du
                .cross(&dv)
                .try_normalize(1e-12)
                .unwrap_or_else(Vector3::z);
            let n = if n.z < 0.0 { -n } else { n };
            let p = at(i, j) + n * half_thickness_m;
            out.push([p.x, p.y, p.z]);
        }
    }
    out
}

/// A rotation taking the workspace's z to `z` and as close to `reference` as possible.
pub fn rotation_with_z(z: &Vector3<f64>, reference: &UnitQuaternion<f64>) -> UnitQuaternion<f64> {
    let current = reference * Vector3::z();
    let turn =
        UnitQuaternion::rotation_between(&current, z).unwrap_or_else(UnitQuaternion::identity);
    turn * reference
}

/// A pose from a translation and a rotation (shorthand).
pub fn pose_at(p: &Point3<f64>, rotation: UnitQuaternion<f64>) -> Pose {
    Pose::from_parts(Translation3::from(p.coords), rotation)
}

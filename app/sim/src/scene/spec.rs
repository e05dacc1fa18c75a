//! The physical description of a scene: table, pad, instruments, objects, solver settings.
//!
//! Every field has a unit in its name and a default; task files (`assets/scenes/*.toml`)
//! state them explicitly. [`Checker`] range-checks them, naming the file and the field.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::error::SceneError;

/// Table, pad, instruments, grasping and solver settings shared by every task.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SceneSpec {
    /// Magnitude of gravity (along workspace −z), m/s².
    pub gravity_m_s2: f64,
    /// The table (its top is the workspace's z = 0).
    pub table: TableSpec,
    /// The rigid training pad lying on the table.
    pub pad: PadSpec,
    /// Instrument collision geometry.
    pub instrument: InstrumentSpec,
    /// When jaws hold an object.
    pub grasp: GraspSpec,
    /// Solver settings.
    pub physics: PhysicsSpec,
}

impl Default for SceneSpec {
    fn default() -> Self {
        SceneSpec {
            gravity_m_s2: 9.81,
            table: TableSpec::default(),
            pad: PadSpec::default(),
            instrument: InstrumentSpec::default(),
            grasp: GraspSpec::default(),
            physics: PhysicsSpec::default(),
        }
    }
}

/// The table top.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TableSpec {
    /// Half extents of the top along workspace x and y, m.
    pub half_extents_m: [f64; 2],
    /// Thickness (below z = 0), m.
    pub thickness_m: f64,
    /// Coulomb friction coefficient.
    pub friction: f64,
}

impl Default for TableSpec {
    fn default() -> Self {
        TableSpec {
            half_extents_m: [0.15, 0.15],
            thickness_m: 0.01,
            friction: 0.5,
        }
    }
}

/// The rigid pad (a silicone training block) on the table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PadSpec {
    /// Size along workspace x, y and its height, m.
    pub size_m: [f64; 3],
    /// Centre of its footprint on the table, workspace x and y, m.
    pub center_m: [f64; 2],
    /// Coulomb friction coefficient.
    pub friction: f64,
}

impl Default for PadSpec {
    fn default() -> Self {
        PadSpec {
            size_m: [0.09, 0.07, 0.005],
            center_m: [0.0, 0.005],
            friction: 0.6,
        }
    }
}

impl PadSpec {
    /// Height of the pad's top above the table, m.
    pub fn top_m(&self) -> f64 {
        self.size_m[2]
    }
}

/// Collision geometry of a large needle driver.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct InstrumentSpec {
    /// Jaw length from the hinge to the tip, m.
    pub jaw_length_m: f64,
    /// Jaw width along the hinge axis, m.
    pub jaw_width_m: f64,
    /// Jaw thickness (from the gripping face outwards), m.
    pub jaw_thickness_m: f64,
    /// Radius of the wrist (shaft end to hinge), m.
    pub wrist_radius_m: f64,
    /// Radius of the shaft, m.
    pub shaft_radius_m: f64,
    /// Length of shaft modelled from the wrist back, m. Longer than any insertion (the PSM's
    /// is at most 0.24 m), so that the drawn shaft always reaches past the RCM.
    pub shaft_length_m: f64,
    /// Friction of the jaws' faces against rigid objects.
    pub jaw_friction: f64,
    /// Friction of the instrument against the thread and the tissue.
    pub deformable_friction: f64,
}

impl Default for InstrumentSpec {
    fn default() -> Self {
        InstrumentSpec {
            jaw_length_m: 0.009,
            jaw_width_m: 0.002,
            jaw_thickness_m: 0.001,
            wrist_radius_m: 0.0025,
            shaft_radius_m: 0.003,
            shaft_length_m: 0.25,
            jaw_friction: 0.9,
            deformable_friction: 0.3,
        }
    }
}

/// When an object counts as held.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GraspSpec {
    /// A jaw face within this distance of an object touches it, m.
    pub touch_tolerance_m: f64,
    /// Opening the jaw this far past the angle where it closed on the object releases it, rad.
    pub release_margin_rad: f64,
    /// A held point pulled this far from the jaws slips out, m.
    pub slip_distance_m: f64,
}

impl Default for GraspSpec {
    fn default() -> Self {
        GraspSpec {
            touch_tolerance_m: 0.00015,
            release_margin_rad: 0.05,
            slip_distance_m: 0.004,
        }
    }
}

/// Solver settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PhysicsSpec {
    /// rapier's solver iterations per step.
    pub solver_iterations: usize,
    /// The deformables (thread, tissue) advance in steps of about this long, s.
    pub deformable_step_s: f64,
}

impl Default for PhysicsSpec {
    fn default() -> Self {
        PhysicsSpec {
            solver_iterations: 4,
            deformable_step_s: 0.004,
        }
    }
}

/// A rigid curved suture needle (rapier).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NeedleSpec {
    /// Radius of the arc, m.
    pub radius_m: f64,
    /// Angle the arc spans, rad (π is a half circle).
    pub arc_rad: f64,
    /// Radius of the wire, m.
    pub wire_radius_m: f64,
    /// Mass, kg.
    pub mass_kg: f64,
    /// Coulomb friction coefficient.
    pub friction: f64,
    /// Capsules approximating the arc for contacts.
    pub segments: usize,
}

impl Default for NeedleSpec {
    fn default() -> Self {
        NeedleSpec {
            radius_m: 0.008,
            arc_rad: std::f64::consts::PI,
            wire_radius_m: 0.0004,
            mass_kg: 5e-5,
            friction: 0.6,
            segments: 12,
        }
    }
}

/// A deformable tissue flap on the pad (XPBD), its far edge glued down.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TissueSpec {
    /// Side lengths, m.
    pub size_m: [f64; 2],
    /// Particles along each side.
    pub grid: [usize; 2],
    /// Thickness, m.
    pub thickness_m: f64,
    /// Density, kg/m³.
    pub density_kg_m3: f64,
    /// Membrane compliance, m/N.
    pub stretch_compliance: f64,
    /// Shear compliance, m/N.
    pub shear_compliance: f64,
    /// Bending compliance, 1/(N·m).
    pub bend_compliance: f64,
    /// Velocity damping, 1/s.
    pub damping: f64,
    /// XPBD substeps per deformable step.
    pub substeps: u32,
    /// Friction of the pad under the tissue.
    pub friction: f64,
}

impl Default for TissueSpec {
    fn default() -> Self {
        TissueSpec {
            size_m: [0.04, 0.04],
            grid: [13, 13],
            thickness_m: 0.0025,
            density_kg_m3: 1000.0,
            stretch_compliance: 8e-3,
            shear_compliance: 1.6e-2,
            bend_compliance: 1.5e4,
            damping: 2.0,
            substeps: 8,
            friction: 0.6,
        }
    }
}

/// A suture thread (XPBD rope), one end anchored in the pad.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ThreadSpec {
    /// Length, m.
    pub length_m: f64,
    /// Radius, m.
    pub radius_m: f64,
    /// Linear density, kg/m.
    pub mass_per_m: f64,
    /// Bending compliance, 1/(N·m²).
    pub bend_compliance: f64,
    /// Axial compliance, 1/N.
    pub stretch_compliance: f64,
    /// Velocity damping, 1/s.
    pub damping: f64,
    /// XPBD substeps per deformable step.
    pub substeps: u32,
    /// Friction of the thread on itself.
    pub self_friction: f64,
    /// Friction of the pad under the thread.
    pub friction: f64,
    /// Segment length as a multiple of the radius, in [1, 2].
    pub segment_per_radius: f64,
    /// Height above the pad where the thread leaves it (the top of a small tissue mound the
    /// stitch comes out of), m.
    pub anchor_height_m: f64,
    /// Radius of that mound, m.
    pub anchor_radius_m: f64,
}

impl Default for ThreadSpec {
    fn default() -> Self {
        ThreadSpec {
            length_m: 0.1,
            radius_m: 0.0006,
            mass_per_m: 2e-3,
            bend_compliance: 1e6,
            stretch_compliance: 0.0,
            damping: 2.0,
            substeps: 12,
            self_friction: 0.2,
            friction: 0.5,
            segment_per_radius: 1.8,
            anchor_height_m: 0.006,
            anchor_radius_m: 0.002,
        }
    }
}

/// Range checks that name the file and the field.
#[derive(Debug, Clone)]
pub struct Checker {
    file: PathBuf,
}

impl Checker {
    /// Checks for `file`.
    pub fn new(file: &Path) -> Checker {
        Checker {
            file: file.to_path_buf(),
        }
    }

    /// The error for `field`.
    pub fn invalid(&self, field: &str, reason: String) -> SceneError {
        SceneError::Invalid {
            file: self.file.clone(),
            field: field.to_owned(),
            reason,
        }
    }

    /// `value` must be finite and within `[lo, hi]`.
    pub fn range(&self, field: &str, value: f64, lo: f64, hi: f64) -> Result<(), SceneError> {
        if value.is_finite() && (lo..=hi).contains(&value) {
            Ok(())
        } else {
            Err(self.invalid(field, format!("must be in [{lo}, {hi}], got {value}")))
        }
    }

    /// An integer `value` must be within `[lo, hi]`.
    pub fn count(&self, field: &str, value: usize, lo: usize, hi: usize) -> Result<(), SceneError> {
        if (lo..=hi).contains(&value) {
            Ok(())
        } else {
            Err(self.invalid(field, format!("must be in [{lo}, {hi}], got {value}")))
        }
    }

    /// Checks a whole scene spec.
    pub fn scene(&self, s: &SceneSpec) -> Result<(), SceneError> {
        self.range("scene.gravity_m_s2", s.gravity_m_s2, 0.0, 30.0)?;
        for (i, h) in s.table.half_extents_m.iter().enumerate() {
            self.range(&format!("scene.table.half_extents_m[{i}]"), *h, 0.02, 2.0)?;
        }
        self.range("scene.table.thickness_m", s.table.thickness_m, 1e-3, 0.5)?;
        self.range("scene.table.friction", s.table.friction, 0.0, 5.0)?;
        for (i, v) in s.pad.size_m.iter().enumerate() {
            self.range(&format!("scene.pad.size_m[{i}]"), *v, 1e-3, 0.5)?;
        }
        for (i, v) in s.pad.center_m.iter().enumerate() {
            self.range(&format!("scene.pad.center_m[{i}]"), *v, -0.2, 0.2)?;
        }
        self.range("scene.pad.friction", s.pad.friction, 0.0, 5.0)?;
        let ins = &s.instrument;
        self.range(
            "scene.instrument.jaw_length_m",
            ins.jaw_length_m,
            2e-3,
            0.03,
        )?;
        self.range("scene.instrument.jaw_width_m", ins.jaw_width_m, 5e-4, 0.01)?;
        self.range(
            "scene.instrument.jaw_thickness_m",
            ins.jaw_thickness_m,
            2e-4,
            0.005,
        )?;
        self.range(
            "scene.instrument.wrist_radius_m",
            ins.wrist_radius_m,
            5e-4,
            0.01,
        )?;
        self.range(
            "scene.instrument.shaft_radius_m",
            ins.shaft_radius_m,
            5e-4,
            0.01,
        )?;
        self.range(
            "scene.instrument.shaft_length_m",
            ins.shaft_length_m,
            0.005,
            0.5,
        )?;
        self.range("scene.instrument.jaw_friction", ins.jaw_friction, 0.0, 5.0)?;
        self.range(
            "scene.instrument.deformable_friction",
            ins.deformable_friction,
            0.0,
            5.0,
        )?;
        let g = &s.grasp;
        self.range(
            "scene.grasp.touch_tolerance_m",
            g.touch_tolerance_m,
            0.0,
            2e-3,
        )?;
        self.range(
            "scene.grasp.release_margin_rad",
            g.release_margin_rad,
            0.0,
            0.5,
        )?;
        self.range("scene.grasp.slip_distance_m", g.slip_distance_m, 5e-4, 0.05)?;
        let p = &s.physics;
        self.count(
            "scene.physics.solver_iterations",
            p.solver_iterations,
            1,
            64,
        )?;
        self.range(
            "scene.physics.deformable_step_s",
            p.deformable_step_s,
            1e-4,
            0.02,
        )?;
        Ok(())
    }

    /// Checks a needle spec.
    pub fn needle(&self, n: &NeedleSpec) -> Result<(), SceneError> {
        self.range("needle.radius_m", n.radius_m, 2e-3, 0.03)?;
        self.range("needle.arc_rad", n.arc_rad, 0.5, 6.0)?;
        self.range("needle.wire_radius_m", n.wire_radius_m, 1e-4, 2e-3)?;
        self.range("needle.mass_kg", n.mass_kg, 1e-6, 1e-2)?;
        self.range("needle.friction", n.friction, 0.0, 5.0)?;
        self.count("needle.segments", n.segments, 2, 64)?;
        Ok(())
    }

    /// Checks a tissue spec.
    pub fn tissue(&self, t: &TissueSpec) -> Result<(), SceneError> {
        for (i, v) in t.size_m.iter().enumerate() {
            self.range(&format!("tissue.size_m[{i}]"), *v, 0.005, 0.2)?;
        }
        for (i, v) in t.grid.iter().enumerate() {
            self.count(&format!("tissue.grid[{i}]"), *v, 2, 100)?;
        }
        self.range("tissue.thickness_m", t.thickness_m, 2e-4, 0.02)?;
        self.range("tissue.density_kg_m3", t.density_kg_m3, 10.0, 1e4)?;
        self.range("tissue.stretch_compliance", t.stretch_compliance, 0.0, 10.0)?;
        self.range("tissue.shear_compliance", t.shear_compliance, 0.0, 10.0)?;
        self.range("tissue.bend_compliance", t.bend_compliance, 0.0, 1e9)?;
        self.range("tissue.damping", t.damping, 0.0, 100.0)?;
        self.count("tissue.substeps", t.substeps as usize, 1, 100)?;
        self.range("tissue.friction", t.friction, 0.0, 5.0)?;
        Ok(())
    }

    /// Checks a thread spec.
    pub fn thread(&self, t: &ThreadSpec) -> Result<(), SceneError> {
        self.range("thread.length_m", t.length_m, 0.01, 0.5)?;
        self.range("thread.radius_m", t.radius_m, 1e-4, 2e-3)?;
        self.range("thread.mass_per_m", t.mass_per_m, 1e-5, 1.0)?;
        self.range("thread.bend_compliance", t.bend_compliance, 0.0, 1e12)?;
        self.range("thread.stretch_compliance", t.stretch_compliance, 0.0, 1.0)?;
        self.range("thread.damping", t.damping, 0.0, 100.0)?;
        self.count("thread.substeps", t.substeps as usize, 1, 100)?;
        self.range("thread.self_friction", t.self_friction, 0.0, 5.0)?;
        self.range("thread.friction", t.friction, 0.0, 5.0)?;
        self.range("thread.segment_per_radius", t.segment_per_radius, 1.0, 2.0)?;
        self.range("thread.anchor_height_m", t.anchor_height_m, 0.0, 0.03)?;
        self.range("thread.anchor_radius_m", t.anchor_radius_m, 5e-4, 0.01)?;
        let particles = t.length_m / (t.segment_per_radius * t.radius_m);
        if particles > 2000.0 {
            return Err(self.invalid(
                "thread.radius_m",
                format!(
                    "a {} m thread this thin needs {particles:.0} particles (at most 2000)",
                    t.length_m
                ),
            ));
        }
        Ok(())
    }
}

//! A demo operating-field scene (tissue pad on a drape, two instruments with jaws, a
//! curved needle and a suture) with the simulator's four cameras. Used by the tests, the
//! bench and `examples/demo.rs`; also a reference for building scenes.

use std::f32::consts::TAU;

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use srt_core::camera::PinholeIntrinsics;
use srt_core::frames::Pose;

use crate::projection::look_at;
use crate::{
    Instance, Light, Material, MaterialHandle, Mesh, MeshHandle, RenderError, Renderer, Scene,
    TextureKind, View, shapes,
};

/// Pad top surface, metres above the drape.
const PAD_TOP_M: f32 = 0.006;
/// Top of the pad's solid base; the deformable surface drapes from it at the rim.
const PAD_BASE_TOP_M: f32 = 0.0035;
const PAD_HALF_X_M: f32 = 0.035;
const PAD_HALF_Y_M: f32 = 0.028;
const GRID_NX: usize = 65;
const GRID_NY: usize = 49;
const THREAD_POINTS: usize = 120;
const THREAD_RADIUS_M: f32 = 0.00025;

/// The demo scene and the handles it owns.
pub struct DemoScene {
    scene: Scene,
    pad_surface: MeshHandle,
    pad_surface_mesh: Mesh,
    thread: MeshHandle,
    world_from_needle: Pose,
    tool_poses: [Pose; 2],
    /// Triangles of each static mesh, by handle.
    static_triangles: Vec<(MeshHandle, usize)>,
    thread_triangles: usize,
}

fn translation(x: f64, y: f64, z: f64) -> Pose {
    Isometry3::from_parts(Translation3::new(x, y, z), UnitQuaternion::identity())
}

/// A tool frame at `tip_world` whose +z points from `entry_world` to the tip.
fn tool_pose(entry_world: Point3<f64>, tip_world: Point3<f64>) -> Pose {
    let dir = tip_world - entry_world;
    let rotation = look_at(&(tip_world - dir), &tip_world, &Vector3::z())
        .map(|p| p.rotation)
        .unwrap_or_else(UnitQuaternion::identity);
    Isometry3::from_parts(Translation3::from(tip_world.coords), rotation)
}

impl DemoScene {
    /// Uploads the demo's meshes and materials to `renderer`.
    pub fn new(renderer: &mut Renderer) -> Result<DemoScene, RenderError> {
        let mut static_triangles = Vec::new();
        let mut mesh = |r: &mut Renderer, m: Mesh| {
            let handle = r.create_mesh(&m)?;
            static_triangles.push((handle, m.triangle_count()));
            Ok::<_, RenderError>(handle)
        };
        let drape_mesh = mesh(renderer, shapes::plane(0.15, 0.15, 4.0))?;
        let pad_box = mesh(
            renderer,
            shapes::box_mesh([PAD_HALF_X_M, PAD_HALF_Y_M, 0.5 * PAD_BASE_TOP_M]),
        )?;
        let shaft = mesh(
            renderer,
            shapes::cylinder(0.0042, 0.2, 64).translated([0.0, 0.0, -0.2]),
        )?;
        let wrist = mesh(renderer, shapes::cylinder(0.0036, 0.0065, 64))?;
        let pin = mesh(
            renderer,
            shapes::cylinder(0.0008, 0.0084, 16).translated([0.0, 0.0, -0.0042]),
        )?;
        let jaw = mesh(renderer, shapes::capsule(0.0013, 0.011, 24))?;
        let needle = mesh(
            renderer,
            shapes::needle(0.0085, 0.0004, 0.55 * TAU, 96, 0.15),
        )?;
        let sphere = mesh(renderer, shapes::uv_sphere(1.0, 32))?;

        let drape = renderer.create_material(&Material {
            specular: 0.02,
            ..Material::matte([1.0; 3]).with_texture(TextureKind::Cloth { seed: 7 })
        })?;
        let tissue = renderer.create_material(&Material {
            base_color: [1.0; 3],
            texture: TextureKind::Tissue { seed: 11 },
            // Wet tissue: a soft but noticeable highlight.
            specular: 0.25,
            shininess: 24.0,
            double_sided: true,
        })?;
        let tissue_sides = renderer.create_material(&Material {
            specular: 0.1,
            ..Material::matte([0.85, 0.6, 0.6]).with_texture(TextureKind::Tissue { seed: 12 })
        })?;
        let steel = renderer.create_material(
            &Material::metal([0.72, 0.72, 0.75])
                .with_texture(TextureKind::BrushedMetal { seed: 3 }),
        )?;
        let dark = renderer.create_material(&Material {
            specular: 0.5,
            shininess: 30.0,
            ..Material::matte([0.16, 0.16, 0.18])
        })?;
        let jaw_steel = renderer.create_material(&Material::metal([0.62, 0.62, 0.64]))?;
        let silver = renderer.create_material(&Material {
            specular: 1.0,
            shininess: 90.0,
            ..Material::metal([0.78, 0.78, 0.8])
        })?;
        let suture = renderer.create_material(&Material {
            specular: 0.35,
            shininess: 20.0,
            ..Material::matte([0.12, 0.32, 0.95])
        })?;
        let fat = renderer.create_material(&Material {
            specular: 0.3,
            shininess: 20.0,
            ..Material::matte([0.95, 0.82, 0.45])
        })?;

        let mut pad_surface_mesh = Mesh::default();
        shapes::grid_surface_into(
            &mut pad_surface_mesh,
            GRID_NX,
            GRID_NY,
            &shapes::flat_grid_positions(GRID_NX, GRID_NY, PAD_HALF_X_M, PAD_HALF_Y_M),
        )?;
        let pad_surface = renderer.create_mesh(&pad_surface_mesh)?;
        let thread = renderer.create_mesh(&Mesh::default())?;

        let tool_poses = [
            tool_pose(
                Point3::new(-0.15, 0.09, 0.16),
                Point3::new(-0.013, 0.006, 0.022),
            ),
            tool_pose(
                Point3::new(0.15, 0.07, 0.15),
                Point3::new(0.016, -0.003, 0.0195),
            ),
        ];
        let jaw_half_angles = [0.12f64, 0.35];

        let mut instances = vec![
            Instance::new(drape_mesh, drape, Pose::identity()),
            Instance::new(
                pad_box,
                tissue_sides,
                translation(0.0, 0.0, 0.5 * f64::from(PAD_BASE_TOP_M)),
            ),
            Instance::new(pad_surface, tissue, Pose::identity()),
        ];
        let at =
            |mesh: MeshHandle, material: MaterialHandle, pose: Pose, scale: [f32; 3]| Instance {
                mesh,
                material,
                world_from_mesh: pose,
                scale,
            };
        for (tool, half_angle) in tool_poses.iter().zip(jaw_half_angles) {
            instances.push(at(shaft, steel, *tool, [1.0; 3]));
            instances.push(at(wrist, dark, *tool, [1.0; 3]));
            let pivot = tool * translation(0.0, 0.0, 0.0075);
            // The clevis pin runs across the jaws (along the tool's x axis).
            let pin_pose = pivot
                * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), std::f64::consts::FRAC_PI_2);
            instances.push(at(pin, jaw_steel, pin_pose, [1.0; 3]));
            for sign in [-1.0, 1.0] {
                let jaw_pose = pivot
                    * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), sign * half_angle)
                    * translation(0.0, 0.0, -0.001);
                // Flattened capsules: jaws are thinner across than wide.
                instances.push(at(jaw, jaw_steel, jaw_pose, [1.0, 0.55, 1.0]));
            }
        }
        let needle_pose = Isometry3::from_parts(
            Translation3::new(0.002, 0.011, f64::from(PAD_TOP_M) + 0.0004),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), -0.6),
        );
        instances.push(at(needle, silver, needle_pose, [1.0; 3]));
        instances.push(at(thread, suture, Pose::identity(), [1.0; 3]));
        for (x, y) in [
            (-0.045, -0.036),
            (0.045, -0.036),
            (-0.045, 0.036),
            (0.045, 0.036),
        ] {
            instances.push(at(sphere, steel, translation(x, y, 0.0015), [0.003; 3]));
        }
        instances.push(at(
            sphere,
            fat,
            translation(-0.02, -0.014, f64::from(PAD_TOP_M)),
            [0.005, 0.0035, 0.0018],
        ));

        let views_centre = Self::endoscope_centre();
        let lights = vec![Light {
            position_world: Point3::from(views_centre.translation.vector),
            // Warm halogen-like endoscope light.
            color: [1.0, 0.88, 0.74],
            intensity: 0.022,
            range_m: 0.6,
        }];
        let mut demo = DemoScene {
            scene: Scene {
                instances,
                lights,
                ambient: [0.035, 0.03, 0.03],
                background: [0.03, 0.015, 0.015],
            },
            pad_surface,
            pad_surface_mesh,
            thread,
            world_from_needle: needle_pose,
            tool_poses,
            static_triangles,
            thread_triangles: 0,
        };
        demo.update(renderer, 0.0)?;
        Ok(demo)
    }

    fn endoscope_centre() -> Pose {
        look_at(
            &Point3::new(0.0, -0.075, 0.105),
            &Point3::new(0.0, 0.0, 0.004),
            &Vector3::z(),
        )
        .unwrap_or_else(Pose::identity)
    }

    /// Moves the deformable pad surface (pressed by the right instrument) and the suture to
    /// time `time_s`, updating their meshes in `renderer`.
    pub fn update(&mut self, renderer: &mut Renderer, time_s: f32) -> Result<(), RenderError> {
        // The right instrument's jaw tips press into the tissue.
        let press = self.tool_poses[1] * Point3::new(0.0, 0.0, 0.0185);
        let (px, py) = (press.x as f32, press.y as f32);
        let depth = 0.0018 * (0.75 + 0.25 * (TAU * 0.5 * time_s).sin());
        let mut positions =
            shapes::flat_grid_positions(GRID_NX, GRID_NY, PAD_HALF_X_M, PAD_HALF_Y_M);
        for (k, p) in positions.iter_mut().enumerate() {
            let (i, j) = (k % GRID_NX, k / GRID_NX);
            if i == 0 || j == 0 || i == GRID_NX - 1 || j == GRID_NY - 1 {
                // The rim meets the base, so the sheet reads as the pad's rounded top edge.
                p[2] = PAD_BASE_TOP_M;
                continue;
            }
            let r2 = (p[0] - px).powi(2) + (p[1] - py).powi(2);
            // A dimple under the instrument plus gentle undulation of the tissue.
            p[2] = PAD_TOP_M - depth * (-r2 / (0.006f32 * 0.006)).exp()
                + 0.0004 * (p[0] * 90.0 + 0.7).sin() * (p[1] * 70.0).cos();
        }
        shapes::grid_surface_into(&mut self.pad_surface_mesh, GRID_NX, GRID_NY, &positions)?;
        renderer.update_mesh(self.pad_surface, &self.pad_surface_mesh)?;

        // The suture leaves the needle's back end (angle 0 of its arc).
        let start = self.world_from_needle * Point3::new(0.0085, 0.0, 0.0);
        let (sx, sy) = (start.x as f32, start.y as f32);
        let (ex, ey) = (-0.03f32, -0.022f32);
        let polyline: Vec<[f32; 3]> = (0..THREAD_POINTS)
            .map(|i| {
                let s = i as f32 / (THREAD_POINTS - 1) as f32;
                let (dx, dy) = (ex - sx, ey - sy);
                let len = dx.hypot(dy);
                let (nx, ny) = (-dy / len, dx / len);
                let sway = 0.005 * (TAU * (1.3 * s + 0.2 * time_s)).sin() * s.sqrt();
                let lift = 0.0015 * (-s * 12.0).exp();
                [
                    sx + dx * s + nx * sway,
                    sy + dy * s + ny * sway,
                    PAD_TOP_M + THREAD_RADIUS_M + 0.0003 + lift,
                ]
            })
            .collect();
        let thread = shapes::tube(&polyline, THREAD_RADIUS_M, 10);
        self.thread_triangles = thread.triangle_count();
        renderer.update_mesh(self.thread, &thread)
    }

    /// The scene as of the last [`DemoScene::update`].
    pub fn scene(&self) -> &Scene {
        &self.scene
    }

    /// Triangles in the scene (every instance counted), before culling.
    pub fn triangle_count(&self) -> usize {
        self.scene
            .instances
            .iter()
            .map(|inst| {
                if inst.mesh == self.pad_surface {
                    self.pad_surface_mesh.triangle_count()
                } else if inst.mesh == self.thread {
                    self.thread_triangles
                } else {
                    self.static_triangles
                        .iter()
                        .find(|(h, _)| *h == inst.mesh)
                        .map_or(0, |(_, n)| *n)
                }
            })
            .sum()
    }

    /// The four cameras: endoscope left and right (`endoscope_px` = width, height), then the
    /// wrist cameras of the left and right instrument (`wrist_px`).
    pub fn views(&self, endoscope_px: (u32, u32), wrist_px: (u32, u32)) -> Vec<View> {
        let endoscope = PinholeIntrinsics {
            fx_px: 1100.0,
            fy_px: 1100.0,
            cx_px: 640.0,
            cy_px: 512.0,
            width_px: 1280,
            height_px: 1024,
        }
        .scaled_to(endoscope_px.0, endoscope_px.1);
        let wrist = PinholeIntrinsics {
            fx_px: 380.0,
            fy_px: 380.0,
            cx_px: 320.0,
            cy_px: 240.0,
            width_px: 640,
            height_px: 480,
        }
        .scaled_to(wrist_px.0, wrist_px.1);
        let centre = Self::endoscope_centre();
        let mut views = Vec::with_capacity(4);
        for side in [-1.0, 1.0] {
            // 5 mm stereo baseline along the camera's x axis.
            views.push(View {
                vignette: 0.4,
                ..View::new(centre * translation(side * 0.0025, 0.0, 0.0), endoscope)
            });
        }
        for tool in &self.tool_poses {
            // Mounted 14 mm off the shaft axis, 20 mm behind the wrist, tilted to see the
            // jaws over the shaft.
            let camera = tool
                * translation(0.0, -0.014, -0.02)
                * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), -0.4);
            views.push(View {
                vignette: 0.2,
                ..View::new(camera, wrist)
            });
        }
        views
    }
}

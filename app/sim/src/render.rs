//! Renders the scene's visuals from the four cameras with `srt-render` (wgpu; Mesa's
//! software Vulkan on machines without a GPU) into `CameraFrame`s.
//!
//! Everything is drawn in the workspace frame (small coordinates, good f32 precision): the
//! cameras' TRUE world poses are brought into it. Rigid shapes are meshed once per distinct
//! size and cached; the thread and the tissue surface are re-meshed every frame into reused
//! buffers.

use std::sync::Arc;

use nalgebra::{Point3, Translation3};
use srt_core::camera::{CameraFrame, PerCamera, PixelFormat};
use srt_core::frames::Pose;
use srt_core::time::Timestamp;
use srt_render::{
    Instance, Light, Material, MaterialHandle, Mesh, MeshHandle, RenderError, Renderer,
    RendererOptions, Scene, TextureKind, View, shapes,
};

use crate::cameras::CameraView;
use crate::scene::{MaterialKind, Visual, VisualShape};

/// Rigid shapes are cached by kind and size, in micrometres.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum ShapeKey {
    Box([i64; 3]),
    Capsule([i64; 2]),
    Cylinder([i64; 2]),
    Sphere(i64),
    Needle([i64; 3]),
}

fn um(x: f64) -> i64 {
    (x * 1e6).round() as i64
}

const MATERIALS: [MaterialKind; 8] = [
    MaterialKind::Table,
    MaterialKind::Pad,
    MaterialKind::Tissue,
    MaterialKind::ToolShaft,
    MaterialKind::ToolJaw,
    MaterialKind::Needle,
    MaterialKind::Thread,
    MaterialKind::Anchor,
];

fn material(kind: MaterialKind) -> Material {
    match kind {
        MaterialKind::Table => {
            Material::matte([1.0, 1.0, 1.0]).with_texture(TextureKind::Cloth { seed: 3 })
        }
        MaterialKind::Pad => Material {
            specular: 0.15,
            shininess: 12.0,
            ..Material::matte([0.93, 0.80, 0.74])
        },
        MaterialKind::Tissue => Material {
            specular: 0.35,
            shininess: 24.0,
            ..Material::matte([1.0, 1.0, 1.0]).with_texture(TextureKind::Tissue { seed: 11 })
        }
        .double_sided(),
        MaterialKind::ToolShaft => {
            Material::metal([0.35, 0.36, 0.38]).with_texture(TextureKind::BrushedMetal { seed: 5 })
        }
        MaterialKind::ToolJaw => Material::metal([0.62, 0.63, 0.66]),
        MaterialKind::Needle => Material {
            shininess: 90.0,
            ..Material::metal([0.85, 0.86, 0.9])
        },
        // A violet braided suture (as Vicryl): high contrast against pink tissue.
        MaterialKind::Thread => Material::matte([0.36, 0.16, 0.62]),
        MaterialKind::Anchor => Material::matte([0.25, 0.22, 0.2]),
    }
}

/// What one rendering of the cameras needs, captured from the simulation at one instant.
#[derive(Debug, Clone)]
pub struct RenderInput {
    /// The scene's visuals, workspace frame.
    pub visuals: Vec<Visual>,
    /// The workspace in the world.
    pub world_from_workspace: Pose,
    /// The four cameras at that instant.
    pub views: PerCamera<CameraView>,
}

/// The simulator's camera renderer.
pub struct SimRenderer {
    renderer: Renderer,
    materials: Vec<(MaterialKind, MaterialHandle)>,
    rigid: Vec<(ShapeKey, MeshHandle)>,
    /// Meshes for per-frame geometry, reused in order of appearance.
    dynamic: Vec<(MeshHandle, Mesh)>,
    scene: Scene,
}

/// How wide the endoscope's own light spreads its brightness (its range), metres.
const ENDOSCOPE_LIGHT_RANGE_M: f32 = 0.6;

impl SimRenderer {
    /// A renderer on the default (software if need be) wgpu adapter.
    pub fn new(options: RendererOptions) -> Result<SimRenderer, RenderError> {
        let mut renderer = Renderer::new(options)?;
        let materials = MATERIALS
            .iter()
            .map(|kind| {
                renderer
                    .create_material(&material(*kind))
                    .map(|h| (*kind, h))
            })
            .collect::<Result<Vec<_>, _>>()?;
        Ok(SimRenderer {
            renderer,
            materials,
            rigid: Vec::new(),
            dynamic: Vec::new(),
            scene: Scene {
                instances: Vec::new(),
                lights: Vec::new(),
                ambient: [0.06, 0.05, 0.05],
                background: [0.02, 0.015, 0.015],
            },
        })
    }

    /// The adapter in use (name and backend).
    pub fn adapter_description(&self) -> String {
        self.renderer.adapter_description()
    }

    fn material(&self, kind: MaterialKind) -> Result<MaterialHandle, RenderError> {
        self.materials
            .iter()
            .find(|(k, _)| *k == kind)
            .map(|(_, h)| *h)
            .ok_or_else(|| RenderError::InvalidScene(format!("no material for {kind:?}")))
    }

    fn rigid_mesh(
        &mut self,
        key: ShapeKey,
        build: impl FnOnce() -> Mesh,
    ) -> Result<MeshHandle, RenderError> {
        if let Some((_, handle)) = self.rigid.iter().find(|(k, _)| *k == key) {
            return Ok(*handle);
        }
        let handle = self.renderer.create_mesh(&build())?;
        self.rigid.push((key, handle));
        Ok(handle)
    }

    fn dynamic_mesh(
        &mut self,
        index: usize,
        fill: impl FnOnce(&mut Mesh) -> Result<(), RenderError>,
    ) -> Result<MeshHandle, RenderError> {
        while self.dynamic.len() <= index {
            let mesh = Mesh::default();
            let handle = self.renderer.create_mesh(&shapes::uv_sphere(0.001, 4))?;
            self.dynamic.push((handle, mesh));
        }
        let (handle, mesh) = &mut self.dynamic[index];
        fill(mesh)?;
        self.renderer.update_mesh(*handle, mesh)?;
        Ok(*handle)
    }

    /// Renders `visuals` (workspace frame) from `views` (TRUE world poses) into camera
    /// frames stamped `captured_at` with frame counter `sequence`.
    pub fn render(
        &mut self,
        visuals: &[Visual],
        world_from_workspace: &Pose,
        views: &[CameraView],
        captured_at: Timestamp,
        sequence: u64,
    ) -> Result<Vec<CameraFrame>, RenderError> {
        let mut instances = Vec::with_capacity(visuals.len());
        let mut dynamic_index = 0;
        for visual in visuals {
            let material = self.material(visual.material)?;
            let pose = visual.workspace_from_visual;
            let (mesh, workspace_from_mesh) = match &visual.shape {
                VisualShape::Box { half_extents_m: h } => (
                    self.rigid_mesh(ShapeKey::Box([um(h[0]), um(h[1]), um(h[2])]), || {
                        shapes::box_mesh([h[0] as f32, h[1] as f32, h[2] as f32])
                    })?,
                    pose,
                ),
                VisualShape::Capsule {
                    half_height_m,
                    radius_m,
                } => {
                    // srt-render's capsule spans z = 0..length overall; ours is centred.
                    let overall = 2.0 * (half_height_m + radius_m);
                    let key = ShapeKey::Capsule([um(*half_height_m), um(*radius_m)]);
                    let r = *radius_m as f32;
                    (
                        self.rigid_mesh(key, || shapes::capsule(r, overall as f32, 16))?,
                        pose * Pose::translation(0.0, 0.0, -0.5 * overall),
                    )
                }
                VisualShape::Cylinder {
                    half_height_m,
                    radius_m,
                } => {
                    let key = ShapeKey::Cylinder([um(*half_height_m), um(*radius_m)]);
                    let (r, l) = (*radius_m as f32, 2.0 * *half_height_m as f32);
                    (
                        self.rigid_mesh(key, || shapes::cylinder(r, l, 20))?,
                        pose * Pose::translation(0.0, 0.0, -*half_height_m),
                    )
                }
                VisualShape::Sphere { radius_m } => {
                    let r = *radius_m as f32;
                    (
                        self.rigid_mesh(ShapeKey::Sphere(um(*radius_m)), || {
                            shapes::uv_sphere(r, 16)
                        })?,
                        pose,
                    )
                }
                VisualShape::NeedleArc {
                    radius_m,
                    arc_rad,
                    wire_radius_m,
                } => {
                    let key = ShapeKey::Needle([um(*radius_m), um(*arc_rad), um(*wire_radius_m)]);
                    let (r, a, w) = (*radius_m as f32, *arc_rad as f32, *wire_radius_m as f32);
                    (
                        self.rigid_mesh(key, || shapes::needle(r, w, a, 32, 0.15))?,
                        pose,
                    )
                }
                VisualShape::Rope { points, radius_m } => {
                    let polyline: Vec<[f32; 3]> = points
                        .iter()
                        .map(|p| [p[0] as f32, p[1] as f32, p[2] as f32])
                        .collect();
                    let radius = *radius_m as f32;
                    let handle = self.dynamic_mesh(dynamic_index, |mesh| {
                        *mesh = shapes::tube(&polyline, radius, 8);
                        Ok(())
                    })?;
                    dynamic_index += 1;
                    (handle, pose)
                }
                VisualShape::Surface { nx, ny, points } => {
                    let positions: Vec<[f32; 3]> = points
                        .iter()
                        .map(|p| [p[0] as f32, p[1] as f32, p[2] as f32])
                        .collect();
                    let (nx, ny) = (*nx, *ny);
                    let handle = self.dynamic_mesh(dynamic_index, |mesh| {
                        shapes::grid_surface_into(mesh, nx, ny, &positions)
                    })?;
                    dynamic_index += 1;
                    (handle, pose)
                }
            };
            instances.push(Instance::new(mesh, material, workspace_from_mesh));
        }
        let workspace_from_world = world_from_workspace.inverse();
        let render_views: Vec<View> = views
            .iter()
            .map(|view| {
                let endoscope = matches!(
                    view.camera,
                    srt_core::camera::CameraId::EndoscopeLeft
                        | srt_core::camera::CameraId::EndoscopeRight
                );
                View {
                    world_from_camera: workspace_from_world * view.world_from_camera,
                    intrinsics: view.intrinsics,
                    near_m: 0.002,
                    far_m: 1.0,
                    vignette: if endoscope { 0.375 } else { 0.26 },
                }
            })
            .collect();
        // The endoscope carries its light at its tip; the wrist cameras carry small LEDs.
        let mut lights = Vec::new();
        for (view, render_view) in views.iter().zip(&render_views) {
            let endoscope = matches!(view.camera, srt_core::camera::CameraId::EndoscopeLeft);
            let wrist = matches!(
                view.camera,
                srt_core::camera::CameraId::WristPsm1 | srt_core::camera::CameraId::WristPsm2
            );
            let at = render_view.world_from_camera * Point3::new(0.0025, 0.0, 0.0);
            if endoscope {
                lights.push(Light {
                    position_world: at,
                    color: [1.0, 0.96, 0.9],
                    intensity: 0.02,
                    range_m: ENDOSCOPE_LIGHT_RANGE_M,
                });
            } else if wrist {
                lights.push(Light {
                    position_world: at,
                    color: [1.0, 1.0, 1.0],
                    intensity: 0.0015,
                    range_m: 0.2,
                });
            }
        }
        // A dim fill from above, as the operating room's light through the port.
        lights.push(Light {
            position_world: Point3::from(Translation3::new(0.0, 0.0, 0.4).vector),
            color: [0.9, 0.9, 1.0],
            intensity: 0.02,
            range_m: 2.0,
        });
        self.scene.instances = instances;
        self.scene.lights = lights;
        let images = self.renderer.render(&self.scene, &render_views)?;
        Ok(images
            .into_iter()
            .zip(views)
            .map(|(image, view)| CameraFrame {
                camera: view.camera,
                captured_at,
                sequence,
                width_px: image.width_px,
                height_px: image.height_px,
                format: PixelFormat::Rgb8,
                pixels: Arc::from(image.rgb),
                intrinsics: Some(view.intrinsics),
                endoscope_from_camera: Some(view.endoscope_from_camera),
            })
            .collect())
    }
}

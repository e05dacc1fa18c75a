//! The headless wgpu renderer.

use std::collections::HashMap;
use std::num::NonZeroU64;
use std::sync::{Arc, Mutex, mpsc};

use nalgebra::{Matrix3, Matrix4, Point3, Vector3};
use wgpu::util::DeviceExt;

use crate::TextureKind;
use crate::mesh::GpuVertex;
use crate::projection::clip_from_camera;
use crate::texture::{self, srgb_to_linear};
use crate::{Image, Material, MaterialHandle, Mesh, MeshHandle, RenderError, Scene, View};

/// At most this many lights per scene.
pub const MAX_LIGHTS: usize = 8;

const COLOR_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba8UnormSrgb;
const DEPTH_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;

/// Which wgpu backend to use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum BackendChoice {
    /// `WGPU_BACKEND` if set (e.g. `gl`, `vulkan`), else Vulkan, then GL. Without a GPU
    /// that is lavapipe, then llvmpipe. On the 2-core target the two measured within noise
    /// of each other in every bench case (lavapipe slightly ahead in most criterion runs);
    /// Vulkan is wgpu's primary Linux backend and uses a GPU's Vulkan driver when there is
    /// one, and a machine without `mesa-vulkan-drivers` still falls back to GL.
    #[default]
    Auto,
    /// Vulkan only (lavapipe from `mesa-vulkan-drivers` when there is no GPU).
    Vulkan,
    /// OpenGL ES via EGL only (Mesa llvmpipe when there is no GPU).
    Gl,
}

/// How the renderer is set up.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RendererOptions {
    /// Samples per pixel: 1 (no anti-aliasing, the default: 4× costs software rendering
    /// about 1.7×) or 4 (4× MSAA).
    pub msaa_samples: u32,
    /// Which backend to use.
    pub backend: BackendChoice,
    /// Raise glibc malloc's trim and mmap thresholds once, by allocating and freeing one
    /// 16 MiB block (glibc adapts its thresholds to freed mmap-sized blocks). Mesa's
    /// software rasteriser allocates and frees vertex buffers per draw; with the default
    /// thresholds every frame page-faults that memory back in, which roughly doubled the
    /// per-frame overhead here. Process-wide: freed memory is then kept (up to 32 MiB per
    /// arena) rather than returned to the OS at once.
    pub warm_malloc: bool,
}

impl Default for RendererOptions {
    fn default() -> Self {
        RendererOptions {
            msaa_samples: 1,
            backend: BackendChoice::Auto,
            warm_malloc: true,
        }
    }
}

/// Per-view uniform, as `ViewUniform` in `shader.wgsl`.
#[repr(C)]
#[derive(Debug, Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct ViewGpu {
    clip_from_world: [[f32; 4]; 4],
    camera_position_world: [f32; 4],
    ambient: [f32; 4],
    vignette: [f32; 4],
    counts: [u32; 4],
    lights: [LightGpu; MAX_LIGHTS],
}

#[repr(C)]
#[derive(Debug, Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct LightGpu {
    position_range: [f32; 4],
    color: [f32; 4],
}

/// Per-instance uniform, as `InstanceUniform` in `shader.wgsl`.
#[repr(C)]
#[derive(Debug, Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct InstanceGpu {
    world_from_mesh: [[f32; 4]; 4],
    normal_from_mesh: [[f32; 4]; 3],
}

/// Per-material uniform, as `MaterialUniform` in `shader.wgsl`.
#[repr(C)]
#[derive(Debug, Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct MaterialGpu {
    base_color: [f32; 4],
    params: [f32; 4],
}

/// A uniform buffer of equal-sized slots bound with a dynamic offset.
struct DynamicUniform {
    label: &'static str,
    buffer: wgpu::Buffer,
    bind_group: wgpu::BindGroup,
    stride: u64,
    element_size: u64,
    slots: u64,
}

impl DynamicUniform {
    fn new(
        device: &wgpu::Device,
        layout: &wgpu::BindGroupLayout,
        label: &'static str,
        element_size: u64,
        slots: u64,
    ) -> DynamicUniform {
        let align = u64::from(device.limits().min_uniform_buffer_offset_alignment);
        let stride = element_size.div_ceil(align) * align;
        let slots = slots.max(1);
        let buffer = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size: stride * slots,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some(label),
            layout,
            entries: &[wgpu::BindGroupEntry {
                binding: 0,
                resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                    buffer: &buffer,
                    offset: 0,
                    size: NonZeroU64::new(element_size),
                }),
            }],
        });
        DynamicUniform {
            label,
            buffer,
            bind_group,
            stride,
            element_size,
            slots,
        }
    }

    /// Grows (to the next power of two) so `slots` fit.
    fn ensure(&mut self, device: &wgpu::Device, layout: &wgpu::BindGroupLayout, slots: u64) {
        if slots > self.slots {
            *self = DynamicUniform::new(
                device,
                layout,
                self.label,
                self.element_size,
                slots.next_power_of_two(),
            );
        }
    }

    fn offset(&self, slot: usize) -> u32 {
        // Slots are few (views, instances) and the buffer is far below 4 GiB.
        (self.stride * slot as u64) as u32
    }
}

struct GpuMesh {
    vertex_buffer: wgpu::Buffer,
    index_buffer: wgpu::Buffer,
    index_count: u32,
    /// Bounding sphere, mesh frame, metres (for per-view culling and depth sorting).
    bounds_centre: Vector3<f64>,
    bounds_radius: f64,
}

struct GpuMaterial {
    bind_group: wgpu::BindGroup,
    double_sided: bool,
    textured: bool,
}

/// Pipeline variant: light count, double-sided, textured.
type PipelineKey = (usize, bool, bool);

/// Render targets for one view slot, kept while its size does not change.
struct Target {
    width_px: u32,
    height_px: u32,
    /// Single-sampled colour: the resolve target with MSAA, else drawn to directly.
    color: wgpu::Texture,
    color_view: wgpu::TextureView,
    msaa_view: Option<wgpu::TextureView>,
    depth_view: wgpu::TextureView,
}

/// A headless renderer: no window or surface; images come back to the CPU.
pub struct Renderer {
    device: wgpu::Device,
    queue: wgpu::Queue,
    adapter_info: wgpu::AdapterInfo,
    msaa_samples: u32,
    shader: wgpu::ShaderModule,
    pipeline_layout: wgpu::PipelineLayout,
    /// Pipelines by variant, compiled on first use (each is specialised so llvmpipe runs
    /// constant-count loops and skips work the material does not need).
    pipelines: HashMap<PipelineKey, wgpu::RenderPipeline>,
    view_layout: wgpu::BindGroupLayout,
    instance_layout: wgpu::BindGroupLayout,
    material_layout: wgpu::BindGroupLayout,
    sampler: wgpu::Sampler,
    view_uniforms: DynamicUniform,
    instance_uniforms: DynamicUniform,
    meshes: Vec<GpuMesh>,
    materials: Vec<GpuMaterial>,
    targets: Vec<Target>,
    readback: Option<wgpu::Buffer>,
    staging: Vec<u8>,
    /// Per view: instance indices to draw, front to back, culled to the view.
    draw_lists: Vec<Vec<usize>>,
    depth_sort: Vec<(f64, usize)>,
    errors: Arc<Mutex<Vec<String>>>,
}

/// The order in which `Auto` tries backends when `WGPU_BACKEND` is unset.
fn backend_order(choice: BackendChoice) -> Vec<wgpu::Backends> {
    match choice {
        BackendChoice::Auto => match wgpu::Backends::from_env() {
            Some(from_env) => vec![from_env],
            None => vec![wgpu::Backends::VULKAN, wgpu::Backends::GL],
        },
        BackendChoice::Vulkan => vec![wgpu::Backends::VULKAN],
        BackendChoice::Gl => vec![wgpu::Backends::GL],
    }
}

fn backends_name(backends: wgpu::Backends) -> String {
    let mut names = Vec::new();
    for (flag, name) in [
        (wgpu::Backends::VULKAN, "vulkan"),
        (wgpu::Backends::GL, "gl"),
        (wgpu::Backends::METAL, "metal"),
        (wgpu::Backends::DX12, "dx12"),
        (wgpu::Backends::BROWSER_WEBGPU, "webgpu"),
        (wgpu::Backends::NOOP, "noop"),
    ] {
        if backends.contains(flag) {
            names.push(name);
        }
    }
    if names.is_empty() {
        "none".to_owned()
    } else {
        names.join("+")
    }
}

/// Formats the backends tried and their failures, for [`RenderError::NoAdapter`].
pub(crate) fn describe_attempts(attempts: &[(wgpu::Backends, String)]) -> String {
    if attempts.is_empty() {
        return "no backends".to_owned();
    }
    attempts
        .iter()
        .map(|(b, why)| format!("{}: {why}", backends_name(*b)))
        .collect::<Vec<_>>()
        .join("; ")
}

fn take_errors(errors: &Mutex<Vec<String>>, during: &'static str) -> Result<(), RenderError> {
    let mut list = errors
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner());
    if list.is_empty() {
        return Ok(());
    }
    let message = list.join("; ");
    list.clear();
    Err(RenderError::Wgpu { during, message })
}

fn to_cols(m: &Matrix4<f64>) -> [[f32; 4]; 4] {
    let mut out = [[0.0; 4]; 4];
    for (c, col) in out.iter_mut().enumerate() {
        for (r, v) in col.iter_mut().enumerate() {
            *v = m[(r, c)] as f32;
        }
    }
    out
}

/// The shading pipeline for `light_count` lights, culling back faces unless `double_sided`,
/// sampling the albedo texture only if `textured`.
fn create_pipeline(
    device: &wgpu::Device,
    shader: &wgpu::ShaderModule,
    layout: &wgpu::PipelineLayout,
    msaa_samples: u32,
    (light_count, double_sided, textured): PipelineKey,
) -> wgpu::RenderPipeline {
    let vertex_attributes =
        wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x3, 2 => Float32x2];
    let constants = [
        ("LIGHT_COUNT", light_count as f64),
        ("HAS_TEXTURE", if textured { 1.0 } else { 0.0 }),
    ];
    device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
        label: Some("srt-render"),
        layout: Some(layout),
        vertex: wgpu::VertexState {
            module: shader,
            entry_point: Some("vs_main"),
            compilation_options: Default::default(),
            buffers: &[Some(wgpu::VertexBufferLayout {
                array_stride: size_of::<GpuVertex>() as u64,
                step_mode: wgpu::VertexStepMode::Vertex,
                attributes: &vertex_attributes,
            })],
        },
        primitive: wgpu::PrimitiveState {
            topology: wgpu::PrimitiveTopology::TriangleList,
            // Right-hand-rule triangles stay CCW through the y-flipping projection.
            front_face: wgpu::FrontFace::Ccw,
            cull_mode: if double_sided {
                None
            } else {
                Some(wgpu::Face::Back)
            },
            ..Default::default()
        },
        depth_stencil: Some(wgpu::DepthStencilState {
            format: DEPTH_FORMAT,
            depth_write_enabled: Some(true),
            // Reversed z: nearer is larger.
            depth_compare: Some(wgpu::CompareFunction::Greater),
            stencil: Default::default(),
            bias: Default::default(),
        }),
        multisample: wgpu::MultisampleState {
            count: msaa_samples,
            mask: !0,
            alpha_to_coverage_enabled: false,
        },
        fragment: Some(wgpu::FragmentState {
            module: shader,
            entry_point: Some("fs_main"),
            compilation_options: wgpu::PipelineCompilationOptions {
                constants: &constants,
                ..Default::default()
            },
            targets: &[Some(wgpu::ColorTargetState {
                format: COLOR_FORMAT,
                blend: None,
                write_mask: wgpu::ColorWrites::ALL,
            })],
        }),
        multiview_mask: None,
        cache: None,
    })
}

fn srgb3_to_linear(c: [f32; 3]) -> [f32; 3] {
    c.map(|x| srgb_to_linear(x.clamp(0.0, 1.0)))
}

impl Renderer {
    /// Creates a headless renderer on the first backend that yields an adapter (see
    /// [`BackendChoice`]).
    pub fn new(options: RendererOptions) -> Result<Renderer, RenderError> {
        if options.msaa_samples != 1 && options.msaa_samples != 4 {
            return Err(RenderError::InvalidOptions(format!(
                "msaa_samples must be 1 or 4, got {}",
                options.msaa_samples
            )));
        }
        let mut attempts = Vec::new();
        let mut found = None;
        for backends in backend_order(options.backend) {
            let mut descriptor = wgpu::InstanceDescriptor::new_without_display_handle().with_env();
            descriptor.backends = backends;
            let instance = wgpu::Instance::new(descriptor);
            let request = instance.request_adapter(&wgpu::RequestAdapterOptions {
                power_preference: wgpu::PowerPreference::HighPerformance,
                // CPU adapters (lavapipe, llvmpipe) are allowed but a real GPU wins.
                force_fallback_adapter: false,
                compatible_surface: None,
                apply_limit_buckets: false,
            });
            match pollster::block_on(request) {
                Ok(adapter) => {
                    found = Some(adapter);
                    break;
                }
                Err(e) => attempts.push((backends, e.to_string())),
            }
        }
        let Some(adapter) = found else {
            return Err(RenderError::NoAdapter {
                tried: describe_attempts(&attempts),
            });
        };
        let adapter_info = adapter.get_info();
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("srt-render"),
            required_features: wgpu::Features::empty(),
            required_limits: adapter.limits(),
            ..Default::default()
        }))
        .map_err(|e| RenderError::Device {
            adapter: describe_adapter(&adapter_info),
            reason: e.to_string(),
        })?;
        // wgpu's default handler panics; collect errors and report them as RenderError.
        let errors = Arc::new(Mutex::new(Vec::new()));
        let sink = Arc::clone(&errors);
        device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
            sink.lock()
                .unwrap_or_else(|poisoned| poisoned.into_inner())
                .push(e.to_string());
        }));
        if options.warm_malloc {
            // black_box keeps the optimiser from eliding the allocation.
            drop(std::hint::black_box(Vec::<u8>::with_capacity(16 << 20)));
        }
        Renderer::build(device, queue, adapter_info, options, errors)
    }

    fn build(
        device: wgpu::Device,
        queue: wgpu::Queue,
        adapter_info: wgpu::AdapterInfo,
        options: RendererOptions,
        errors: Arc<Mutex<Vec<String>>>,
    ) -> Result<Renderer, RenderError> {
        let msaa_samples = options.msaa_samples;
        let uniform_entry = |binding, dynamic, size: u64, visibility| wgpu::BindGroupLayoutEntry {
            binding,
            visibility,
            ty: wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Uniform,
                has_dynamic_offset: dynamic,
                min_binding_size: NonZeroU64::new(size),
            },
            count: None,
        };
        let both = wgpu::ShaderStages::VERTEX | wgpu::ShaderStages::FRAGMENT;
        let view_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("view"),
            entries: &[uniform_entry(0, true, size_of::<ViewGpu>() as u64, both)],
        });
        let instance_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("instance"),
            entries: &[uniform_entry(
                0,
                true,
                size_of::<InstanceGpu>() as u64,
                wgpu::ShaderStages::VERTEX,
            )],
        });
        let material_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("material"),
            entries: &[
                uniform_entry(
                    0,
                    false,
                    size_of::<MaterialGpu>() as u64,
                    wgpu::ShaderStages::FRAGMENT,
                ),
                wgpu::BindGroupLayoutEntry {
                    binding: 1,
                    visibility: wgpu::ShaderStages::FRAGMENT,
                    ty: wgpu::BindingType::Texture {
                        sample_type: wgpu::TextureSampleType::Float { filterable: true },
                        view_dimension: wgpu::TextureViewDimension::D2,
                        multisampled: false,
                    },
                    count: None,
                },
                wgpu::BindGroupLayoutEntry {
                    binding: 2,
                    visibility: wgpu::ShaderStages::FRAGMENT,
                    ty: wgpu::BindingType::Sampler(wgpu::SamplerBindingType::Filtering),
                    count: None,
                },
            ],
        });
        let shader = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("srt-render shader"),
            source: wgpu::ShaderSource::Wgsl(include_str!("shader.wgsl").into()),
        });
        let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("srt-render"),
            bind_group_layouts: &[
                Some(&view_layout),
                Some(&instance_layout),
                Some(&material_layout),
            ],
            immediate_size: 0,
        });
        let sampler = device.create_sampler(&wgpu::SamplerDescriptor {
            label: Some("albedo"),
            address_mode_u: wgpu::AddressMode::Repeat,
            address_mode_v: wgpu::AddressMode::Repeat,
            address_mode_w: wgpu::AddressMode::Repeat,
            mag_filter: wgpu::FilterMode::Linear,
            min_filter: wgpu::FilterMode::Linear,
            // Nearest mip level: trilinear costs llvmpipe a second set of fetches for no
            // visible gain in still images.
            mipmap_filter: wgpu::MipmapFilterMode::Nearest,
            ..Default::default()
        });
        let view_uniforms = DynamicUniform::new(
            &device,
            &view_layout,
            "views",
            size_of::<ViewGpu>() as u64,
            4,
        );
        let instance_uniforms = DynamicUniform::new(
            &device,
            &instance_layout,
            "instances",
            size_of::<InstanceGpu>() as u64,
            32,
        );
        // The common case up front, so shader problems surface in `new`.
        let mut pipelines = HashMap::new();
        let key = (1, false, true);
        pipelines.insert(
            key,
            create_pipeline(&device, &shader, &pipeline_layout, msaa_samples, key),
        );
        take_errors(&errors, "renderer setup")?;
        Ok(Renderer {
            device,
            queue,
            adapter_info,
            msaa_samples,
            shader,
            pipeline_layout,
            pipelines,
            view_layout,
            instance_layout,
            material_layout,
            sampler,
            view_uniforms,
            instance_uniforms,
            meshes: Vec::new(),
            materials: Vec::new(),
            targets: Vec::new(),
            readback: None,
            staging: Vec::new(),
            draw_lists: Vec::new(),
            depth_sort: Vec::new(),
            errors,
        })
    }

    /// The adapter's name, backend and driver, e.g. "llvmpipe (LLVM 15.0.6, 256 bits)
    /// (Vulkan, Cpu, driver llvmpipe Mesa 22.3.6)".
    pub fn adapter_description(&self) -> String {
        describe_adapter(&self.adapter_info)
    }

    /// The backend in use.
    pub fn backend(&self) -> wgpu::Backend {
        self.adapter_info.backend
    }

    /// Samples per pixel (1 or 4).
    pub fn msaa_samples(&self) -> u32 {
        self.msaa_samples
    }

    fn mesh_buffers(&self, mesh: &Mesh, label: &str) -> GpuMesh {
        // Never zero-sized: an empty mesh still gets a (tiny) buffer to update later.
        let vertices = mesh.interleaved();
        let mut vertex_bytes: Vec<u8> = bytemuck::cast_slice(&vertices).to_vec();
        vertex_bytes.resize(vertex_bytes.len().max(size_of::<GpuVertex>()), 0);
        let mut index_bytes: Vec<u8> = bytemuck::cast_slice(&mesh.indices).to_vec();
        index_bytes.resize(index_bytes.len().max(4), 0);
        let vertex_buffer = self
            .device
            .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some(label),
                contents: &vertex_bytes,
                usage: wgpu::BufferUsages::VERTEX | wgpu::BufferUsages::COPY_DST,
            });
        let index_buffer = self
            .device
            .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some(label),
                contents: &index_bytes,
                usage: wgpu::BufferUsages::INDEX | wgpu::BufferUsages::COPY_DST,
            });
        let (bounds_centre, bounds_radius) = bounding_sphere(&mesh.positions);
        GpuMesh {
            vertex_buffer,
            index_buffer,
            index_count: mesh.indices.len() as u32,
            bounds_centre,
            bounds_radius,
        }
    }

    /// Uploads `mesh`.
    pub fn create_mesh(&mut self, mesh: &Mesh) -> Result<MeshHandle, RenderError> {
        mesh.validate()?;
        let gpu = self.mesh_buffers(mesh, "mesh");
        take_errors(&self.errors, "create_mesh")?;
        self.meshes.push(gpu);
        Ok(MeshHandle((self.meshes.len() - 1) as u32))
    }

    /// Replaces the mesh behind `handle` (the vertex and index counts may change). Its
    /// buffers are reused when the new data fits, so per-frame ropes and sheets allocate
    /// nothing.
    pub fn update_mesh(&mut self, handle: MeshHandle, mesh: &Mesh) -> Result<(), RenderError> {
        mesh.validate()?;
        let count = self.meshes.len();
        let Some(existing) = self.meshes.get(handle.0 as usize) else {
            return Err(RenderError::UnknownMesh(handle.0, count));
        };
        let vertices = mesh.interleaved();
        let vertex_bytes: &[u8] = bytemuck::cast_slice(&vertices);
        let index_bytes: &[u8] = bytemuck::cast_slice(&mesh.indices);
        let fits = vertex_bytes.len() as u64 <= existing.vertex_buffer.size()
            && index_bytes.len() as u64 <= existing.index_buffer.size();
        if fits {
            if !vertex_bytes.is_empty() {
                self.queue
                    .write_buffer(&existing.vertex_buffer, 0, vertex_bytes);
            }
            if !index_bytes.is_empty() {
                self.queue
                    .write_buffer(&existing.index_buffer, 0, index_bytes);
            }
            let (bounds_centre, bounds_radius) = bounding_sphere(&mesh.positions);
            let m = &mut self.meshes[handle.0 as usize];
            m.index_count = mesh.indices.len() as u32;
            m.bounds_centre = bounds_centre;
            m.bounds_radius = bounds_radius;
        } else {
            let gpu = self.mesh_buffers(mesh, "mesh (resized)");
            self.meshes[handle.0 as usize] = gpu;
        }
        take_errors(&self.errors, "update_mesh")
    }

    /// Uploads `material`, generating its procedural texture.
    pub fn create_material(&mut self, material: &Material) -> Result<MaterialHandle, RenderError> {
        if !material.base_color.iter().all(|c| c.is_finite()) {
            return Err(RenderError::InvalidMaterial(format!(
                "base colour {:?} is not finite",
                material.base_color
            )));
        }
        if !(material.specular >= 0.0 && material.specular.is_finite()) {
            return Err(RenderError::InvalidMaterial(format!(
                "specular must be finite and ≥ 0, got {}",
                material.specular
            )));
        }
        if !(material.shininess >= 1.0 && material.shininess.is_finite()) {
            return Err(RenderError::InvalidMaterial(format!(
                "shininess must be finite and ≥ 1, got {}",
                material.shininess
            )));
        }
        let data = texture::generate(material.texture);
        let texture = self.device.create_texture(&wgpu::TextureDescriptor {
            label: Some("albedo"),
            size: wgpu::Extent3d {
                width: data.size_px,
                height: data.size_px,
                depth_or_array_layers: 1,
            },
            mip_level_count: data.levels.len() as u32,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format: wgpu::TextureFormat::Rgba8UnormSrgb,
            usage: wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST,
            view_formats: &[],
        });
        for (level, bytes) in data.levels.iter().enumerate() {
            let size = (data.size_px >> level).max(1);
            self.queue.write_texture(
                wgpu::TexelCopyTextureInfo {
                    texture: &texture,
                    mip_level: level as u32,
                    origin: wgpu::Origin3d::ZERO,
                    aspect: wgpu::TextureAspect::All,
                },
                bytes,
                wgpu::TexelCopyBufferLayout {
                    offset: 0,
                    bytes_per_row: Some(4 * size),
                    rows_per_image: Some(size),
                },
                wgpu::Extent3d {
                    width: size,
                    height: size,
                    depth_or_array_layers: 1,
                },
            );
        }
        let [r, g, b] = srgb3_to_linear(material.base_color);
        let uniform = MaterialGpu {
            base_color: [r, g, b, 1.0],
            params: [
                material.specular,
                material.shininess * std::f32::consts::LOG2_E,
                0.0,
                0.0,
            ],
        };
        let buffer = self
            .device
            .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("material"),
                contents: bytemuck::bytes_of(&uniform),
                usage: wgpu::BufferUsages::UNIFORM,
            });
        let texture_view = texture.create_view(&wgpu::TextureViewDescriptor::default());
        let bind_group = self.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("material"),
            layout: &self.material_layout,
            entries: &[
                wgpu::BindGroupEntry {
                    binding: 0,
                    resource: buffer.as_entire_binding(),
                },
                wgpu::BindGroupEntry {
                    binding: 1,
                    resource: wgpu::BindingResource::TextureView(&texture_view),
                },
                wgpu::BindGroupEntry {
                    binding: 2,
                    resource: wgpu::BindingResource::Sampler(&self.sampler),
                },
            ],
        });
        take_errors(&self.errors, "create_material")?;
        self.materials.push(GpuMaterial {
            bind_group,
            double_sided: material.double_sided,
            textured: material.texture != TextureKind::None,
        });
        Ok(MaterialHandle((self.materials.len() - 1) as u32))
    }

    fn validate(&self, scene: &Scene, views: &[View]) -> Result<(), RenderError> {
        let max_dim = self.device.limits().max_texture_dimension_2d;
        for (index, v) in views.iter().enumerate() {
            let bad = |reason: String| Err(RenderError::InvalidView { index, reason });
            let k = &v.intrinsics;
            if k.width_px == 0 || k.height_px == 0 || k.width_px > max_dim || k.height_px > max_dim
            {
                return bad(format!(
                    "image size {} × {} px is outside 1..={max_dim}",
                    k.width_px, k.height_px
                ));
            }
            let finite = [k.fx_px, k.fy_px, k.cx_px, k.cy_px]
                .iter()
                .all(|c| c.is_finite());
            if !(finite && k.fx_px > 0.0 && k.fy_px > 0.0) {
                return bad(format!(
                    "intrinsics must be finite with positive focal lengths, got {k:?}"
                ));
            }
            if !(v.near_m > 0.0 && v.far_m > v.near_m && v.far_m.is_finite()) {
                return bad(format!(
                    "need 0 < near_m < far_m < ∞, got near_m {} and far_m {}",
                    v.near_m, v.far_m
                ));
            }
            if !(v.vignette >= 0.0 && v.vignette.is_finite()) {
                return bad(format!(
                    "vignette must be finite and ≥ 0, got {}",
                    v.vignette
                ));
            }
            let p = v.world_from_camera.to_homogeneous();
            if !p.iter().all(|c| c.is_finite()) {
                return bad("world_from_camera is not finite".to_owned());
            }
        }
        if scene.lights.len() > MAX_LIGHTS {
            return Err(RenderError::InvalidScene(format!(
                "{} lights, at most {MAX_LIGHTS} are supported",
                scene.lights.len()
            )));
        }
        for (i, l) in scene.lights.iter().enumerate() {
            let finite = l.position_world.iter().all(|c| c.is_finite())
                && l.color.iter().all(|c| c.is_finite())
                && l.intensity.is_finite();
            if !(finite && l.range_m > 0.0 && l.range_m.is_finite() && l.intensity >= 0.0) {
                return Err(RenderError::InvalidScene(format!(
                    "light {i} needs finite position, colour and intensity ≥ 0 and range_m > 0, \
                     got {l:?}"
                )));
            }
        }
        for (i, inst) in scene.instances.iter().enumerate() {
            if inst.mesh.0 as usize >= self.meshes.len() {
                return Err(RenderError::UnknownMesh(inst.mesh.0, self.meshes.len()));
            }
            if inst.material.0 as usize >= self.materials.len() {
                return Err(RenderError::UnknownMaterial(
                    inst.material.0,
                    self.materials.len(),
                ));
            }
            if !inst.scale.iter().all(|s| *s > 0.0 && s.is_finite()) {
                return Err(RenderError::InvalidScene(format!(
                    "instance {i}: scale must be finite and > 0, got {:?}",
                    inst.scale
                )));
            }
            if !inst
                .world_from_mesh
                .to_homogeneous()
                .iter()
                .all(|c| c.is_finite())
            {
                return Err(RenderError::InvalidScene(format!(
                    "instance {i}: world_from_mesh is not finite"
                )));
            }
        }
        Ok(())
    }

    fn ensure_target(&mut self, slot: usize, width_px: u32, height_px: u32) {
        if let Some(t) = self.targets.get(slot)
            && t.width_px == width_px
            && t.height_px == height_px
        {
            return;
        }
        let size = wgpu::Extent3d {
            width: width_px,
            height: height_px,
            depth_or_array_layers: 1,
        };
        let texture = |label, samples, format, usage| {
            self.device.create_texture(&wgpu::TextureDescriptor {
                label: Some(label),
                size,
                mip_level_count: 1,
                sample_count: samples,
                dimension: wgpu::TextureDimension::D2,
                format,
                usage,
                view_formats: &[],
            })
        };
        let color = texture(
            "color",
            1,
            COLOR_FORMAT,
            wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC,
        );
        let msaa_view = (self.msaa_samples > 1).then(|| {
            texture(
                "color msaa",
                self.msaa_samples,
                COLOR_FORMAT,
                wgpu::TextureUsages::RENDER_ATTACHMENT,
            )
            .create_view(&Default::default())
        });
        let depth_view = texture(
            "depth",
            self.msaa_samples,
            DEPTH_FORMAT,
            wgpu::TextureUsages::RENDER_ATTACHMENT,
        )
        .create_view(&Default::default());
        let target = Target {
            width_px,
            height_px,
            color_view: color.create_view(&Default::default()),
            color,
            msaa_view,
            depth_view,
        };
        if slot < self.targets.len() {
            self.targets[slot] = target;
        } else {
            self.targets.push(target);
        }
    }

    /// Renders `scene` from every view: all views in one submission and one readback.
    /// Images come back in the order of `views`, each `width_px × height_px` of its
    /// intrinsics.
    pub fn render(&mut self, scene: &Scene, views: &[View]) -> Result<Vec<Image>, RenderError> {
        self.validate(scene, views)?;
        if views.is_empty() {
            return Ok(Vec::new());
        }
        self.write_view_uniforms(scene, views);
        self.write_instance_uniforms(scene);
        for (slot, v) in views.iter().enumerate() {
            self.ensure_target(slot, v.intrinsics.width_px, v.intrinsics.height_px);
        }
        let light_count = scene.lights.len();
        for inst in &scene.instances {
            let m = &self.materials[inst.material.0 as usize];
            let key = (light_count, m.double_sided, m.textured);
            if !self.pipelines.contains_key(&key) {
                let pipeline = create_pipeline(
                    &self.device,
                    &self.shader,
                    &self.pipeline_layout,
                    self.msaa_samples,
                    key,
                );
                self.pipelines.insert(key, pipeline);
            }
        }
        self.build_draw_lists(scene, views);
        // Readback layout: rows padded to wgpu's 256-byte copy alignment, views back to back.
        let mut regions = Vec::with_capacity(views.len());
        let mut total = 0u64;
        for v in views {
            let padded_row = u64::from(v.intrinsics.width_px * 4)
                .div_ceil(u64::from(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT))
                * u64::from(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT);
            regions.push((total, padded_row));
            total += padded_row * u64::from(v.intrinsics.height_px);
        }
        if self.readback.as_ref().is_none_or(|b| b.size() < total) {
            self.readback = Some(self.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("readback"),
                size: total,
                usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            }));
        }
        let Some(readback) = self.readback.as_ref() else {
            return Err(RenderError::Readback("no readback buffer".to_owned()));
        };

        let background = srgb3_to_linear(scene.background).map(f64::from);
        let mut encoder = self
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("render"),
            });
        for slot in 0..views.len() {
            let target = &self.targets[slot];
            let (view, resolve_target) = match &target.msaa_view {
                Some(msaa) => (msaa, Some(&target.color_view)),
                None => (&target.color_view, None),
            };
            {
                let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
                    label: Some("view"),
                    color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                        view,
                        depth_slice: None,
                        resolve_target,
                        ops: wgpu::Operations {
                            load: wgpu::LoadOp::Clear(wgpu::Color {
                                r: background[0],
                                g: background[1],
                                b: background[2],
                                a: 1.0,
                            }),
                            // The multisampled image is not needed after the resolve.
                            store: if resolve_target.is_some() {
                                wgpu::StoreOp::Discard
                            } else {
                                wgpu::StoreOp::Store
                            },
                        },
                    })],
                    depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                        view: &target.depth_view,
                        depth_ops: Some(wgpu::Operations {
                            load: wgpu::LoadOp::Clear(0.0),
                            store: wgpu::StoreOp::Discard,
                        }),
                        stencil_ops: None,
                    }),
                    timestamp_writes: None,
                    occlusion_query_set: None,
                    multiview_mask: None,
                });
                pass.set_bind_group(
                    0,
                    &self.view_uniforms.bind_group,
                    &[self.view_uniforms.offset(slot)],
                );
                let (mut bound_pipeline, mut bound_material, mut bound_mesh) = (None, None, None);
                for &i in &self.draw_lists[slot] {
                    let inst = &scene.instances[i];
                    let mesh = &self.meshes[inst.mesh.0 as usize];
                    let material = &self.materials[inst.material.0 as usize];
                    let key = (light_count, material.double_sided, material.textured);
                    if bound_pipeline != Some(key) {
                        let Some(pipeline) = self.pipelines.get(&key) else {
                            continue;
                        };
                        pass.set_pipeline(pipeline);
                        bound_pipeline = Some(key);
                    }
                    if bound_material != Some(inst.material) {
                        pass.set_bind_group(2, &material.bind_group, &[]);
                        bound_material = Some(inst.material);
                    }
                    if bound_mesh != Some(inst.mesh) {
                        pass.set_vertex_buffer(0, mesh.vertex_buffer.slice(..));
                        pass.set_index_buffer(
                            mesh.index_buffer.slice(..),
                            wgpu::IndexFormat::Uint32,
                        );
                        bound_mesh = Some(inst.mesh);
                    }
                    pass.set_bind_group(
                        1,
                        &self.instance_uniforms.bind_group,
                        &[self.instance_uniforms.offset(i)],
                    );
                    pass.draw_indexed(0..mesh.index_count, 0, 0..1);
                }
            }
        }
        // Copies after all passes: llvmpipe can then bin one view while rasterising the
        // previous one, instead of waiting for each view before the next.
        for (slot, v) in views.iter().enumerate() {
            let target = &self.targets[slot];
            let (offset, padded_row) = regions[slot];
            encoder.copy_texture_to_buffer(
                wgpu::TexelCopyTextureInfo {
                    texture: &target.color,
                    mip_level: 0,
                    origin: wgpu::Origin3d::ZERO,
                    aspect: wgpu::TextureAspect::All,
                },
                wgpu::TexelCopyBufferInfo {
                    buffer: readback,
                    layout: wgpu::TexelCopyBufferLayout {
                        offset,
                        bytes_per_row: Some(padded_row as u32),
                        rows_per_image: Some(v.intrinsics.height_px),
                    },
                },
                wgpu::Extent3d {
                    width: v.intrinsics.width_px,
                    height: v.intrinsics.height_px,
                    depth_or_array_layers: 1,
                },
            );
        }
        self.queue.submit([encoder.finish()]);
        let (sender, receiver) = mpsc::channel();
        readback.map_async(wgpu::MapMode::Read, 0..total, move |result| {
            // The receiver outlives the poll below, so a failed send cannot happen.
            let _ = sender.send(result);
        });
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| RenderError::Readback(format!("waiting for the GPU failed: {e}")))?;
        match receiver.try_recv() {
            Ok(Ok(())) => {}
            Ok(Err(e)) => return Err(RenderError::Readback(format!("map_async failed: {e}"))),
            Err(_) => {
                return Err(RenderError::Readback(
                    "the readback buffer was not mapped after waiting".to_owned(),
                ));
            }
        }
        let images = {
            let mapped = readback
                .get_mapped_range(0..total)
                .map_err(|e| RenderError::Readback(format!("get_mapped_range failed: {e}")))?;
            views
                .iter()
                .zip(&regions)
                .map(|(v, &(offset, padded_row))| {
                    let (w, h) = (v.intrinsics.width_px, v.intrinsics.height_px);
                    let start = offset as usize;
                    let end = start + padded_row as usize * h as usize;
                    Image {
                        width_px: w,
                        height_px: h,
                        rgb: rgba_rows_to_rgb(&mapped[start..end], padded_row as usize, w as usize),
                    }
                })
                .collect()
        };
        readback.unmap();
        take_errors(&self.errors, "render")?;
        Ok(images)
    }

    /// Per view: the instances whose bounding spheres touch the view frustum, roughly
    /// front to back, so early depth testing skips shading hidden surfaces.
    fn build_draw_lists(&mut self, scene: &Scene, views: &[View]) {
        self.draw_lists
            .resize_with(views.len().max(self.draw_lists.len()), Vec::new);
        for (slot, v) in views.iter().enumerate() {
            let camera_from_world = v.world_from_camera.inverse();
            self.depth_sort.clear();
            for (i, inst) in scene.instances.iter().enumerate() {
                let mesh = &self.meshes[inst.mesh.0 as usize];
                if mesh.index_count == 0 {
                    continue;
                }
                let s = inst.scale.map(f64::from);
                let centre_mesh = Point3::from(mesh.bounds_centre.component_mul(&Vector3::from(s)));
                let centre = camera_from_world * (inst.world_from_mesh * centre_mesh);
                let radius = mesh.bounds_radius * s.iter().fold(0.0f64, |a, &b| a.max(b));
                if sphere_in_frustum(&centre.coords, radius, v) {
                    // By far extent: large backgrounds (drapes, tables) go last, whatever
                    // their centre's depth, so they are mostly rejected by early depth tests.
                    self.depth_sort.push((centre.z + radius, i));
                }
            }
            // Index breaks ties, so the order (and so the image) is deterministic.
            self.depth_sort
                .sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            let list = &mut self.draw_lists[slot];
            list.clear();
            list.extend(self.depth_sort.iter().map(|&(_, i)| i));
        }
    }

    fn write_view_uniforms(&mut self, scene: &Scene, views: &[View]) {
        self.view_uniforms
            .ensure(&self.device, &self.view_layout, views.len() as u64);
        let stride = self.view_uniforms.stride as usize;
        self.staging.clear();
        self.staging.resize(stride * views.len(), 0);
        let mut lights = [LightGpu {
            position_range: [0.0; 4],
            color: [0.0; 4],
        }; MAX_LIGHTS];
        for (gpu, l) in lights.iter_mut().zip(&scene.lights) {
            let p = l.position_world;
            // The shader wants 1 / range², to window the light without a square root.
            let inv_range2 = 1.0 / (l.range_m * l.range_m);
            gpu.position_range = [p.x as f32, p.y as f32, p.z as f32, inv_range2];
            gpu.color = [
                l.color[0] * l.intensity,
                l.color[1] * l.intensity,
                l.color[2] * l.intensity,
                0.0,
            ];
        }
        for (slot, v) in views.iter().enumerate() {
            let k = &v.intrinsics;
            // Composed in f64 so a camera far from the world origin keeps its precision.
            let clip_from_world = clip_from_camera(k, f64::from(v.near_m), f64::from(v.far_m))
                * v.world_from_camera.inverse().to_homogeneous();
            let eye = v.world_from_camera.translation.vector;
            let (w, h) = (f64::from(k.width_px), f64::from(k.height_px));
            let half_diagonal2 = (w * w + h * h) * 0.25;
            let uniform = ViewGpu {
                clip_from_world: to_cols(&clip_from_world),
                camera_position_world: [eye.x as f32, eye.y as f32, eye.z as f32, 1.0],
                ambient: [scene.ambient[0], scene.ambient[1], scene.ambient[2], 0.0],
                vignette: [
                    (k.cx_px + 0.5) as f32,
                    (k.cy_px + 0.5) as f32,
                    (1.0 / half_diagonal2) as f32,
                    v.vignette,
                ],
                counts: [scene.lights.len() as u32, 0, 0, 0],
                lights,
            };
            self.staging[slot * stride..slot * stride + size_of::<ViewGpu>()]
                .copy_from_slice(bytemuck::bytes_of(&uniform));
        }
        self.queue
            .write_buffer(&self.view_uniforms.buffer, 0, &self.staging);
    }

    fn write_instance_uniforms(&mut self, scene: &Scene) {
        if scene.instances.is_empty() {
            return;
        }
        self.instance_uniforms.ensure(
            &self.device,
            &self.instance_layout,
            scene.instances.len() as u64,
        );
        let stride = self.instance_uniforms.stride as usize;
        self.staging.clear();
        self.staging.resize(stride * scene.instances.len(), 0);
        for (i, inst) in scene.instances.iter().enumerate() {
            let s = Vector3::new(
                f64::from(inst.scale[0]),
                f64::from(inst.scale[1]),
                f64::from(inst.scale[2]),
            );
            let world_from_mesh =
                inst.world_from_mesh.to_homogeneous() * Matrix4::new_nonuniform_scaling(&s);
            // Inverse transpose of R·S is R·S⁻¹.
            let rotation = inst.world_from_mesh.rotation.to_rotation_matrix();
            let normal: Matrix3<f64> =
                rotation.matrix() * Matrix3::from_diagonal(&s.map(|c| 1.0 / c));
            let mut normal_cols = [[0.0f32; 4]; 3];
            for (c, col) in normal_cols.iter_mut().enumerate() {
                for r in 0..3 {
                    col[r] = normal[(r, c)] as f32;
                }
            }
            let uniform = InstanceGpu {
                world_from_mesh: to_cols(&world_from_mesh),
                normal_from_mesh: normal_cols,
            };
            self.staging[i * stride..i * stride + size_of::<InstanceGpu>()]
                .copy_from_slice(bytemuck::bytes_of(&uniform));
        }
        self.queue
            .write_buffer(&self.instance_uniforms.buffer, 0, &self.staging);
    }
}

/// Centre and radius of a sphere around `positions` (the bounding box's centre).
fn bounding_sphere(positions: &[[f32; 3]]) -> (Vector3<f64>, f64) {
    if positions.is_empty() {
        return (Vector3::zeros(), 0.0);
    }
    let mut lo = Vector3::repeat(f64::INFINITY);
    let mut hi = Vector3::repeat(f64::NEG_INFINITY);
    for p in positions {
        let v = Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
        lo = lo.inf(&v);
        hi = hi.sup(&v);
    }
    let centre = (lo + hi) * 0.5;
    let radius = positions
        .iter()
        .map(|p| (Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2])) - centre).norm())
        .fold(0.0, f64::max);
    // A little slack for f32 rounding in the shader.
    (centre, radius * 1.001 + 1e-6)
}

/// Whether a sphere (camera frame, metres) touches the view's frustum: between the near and
/// far planes and inside the four planes through the image edges.
fn sphere_in_frustum(centre: &Vector3<f64>, radius: f64, view: &View) -> bool {
    if centre.z + radius < f64::from(view.near_m) || centre.z - radius > f64::from(view.far_m) {
        return false;
    }
    let k = &view.intrinsics;
    // Image edges in normalised coordinates (x/z, y/z); pixel centres are at integers.
    let left = (-0.5 - k.cx_px) / k.fx_px;
    let right = (f64::from(k.width_px) - 0.5 - k.cx_px) / k.fx_px;
    let top = (-0.5 - k.cy_px) / k.fy_px;
    let bottom = (f64::from(k.height_px) - 0.5 - k.cy_px) / k.fy_px;
    let planes = [
        Vector3::new(1.0, 0.0, -left),
        Vector3::new(-1.0, 0.0, right),
        Vector3::new(0.0, 1.0, -top),
        Vector3::new(0.0, -1.0, bottom),
    ];
    planes.iter().all(|n| n.dot(centre) / n.norm() >= -radius)
}

fn describe_adapter(info: &wgpu::AdapterInfo) -> String {
    format!(
        "{} ({:?}, {:?}, driver {} {})",
        info.name, info.backend, info.device_type, info.driver, info.driver_info
    )
}

/// Drops the alpha channel and the row padding.
fn rgba_rows_to_rgb(padded: &[u8], padded_row: usize, width: usize) -> Vec<u8> {
    let rows = padded.len() / padded_row;
    let mut out = vec![0u8; width * rows * 3];
    for (src, dst) in padded
        .chunks_exact(padded_row)
        .zip(out.chunks_exact_mut(width * 3))
    {
        for (s, d) in src[..width * 4]
            .chunks_exact(4)
            .zip(dst.chunks_exact_mut(3))
        {
            d.copy_from_slice(&s[..3]);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn no_adapter_error_names_backends_and_the_fix() {
        let e = RenderError::NoAdapter {
            tried: describe_attempts(&[
                (
                    wgpu::Backends::VULKAN,
                    "no suitable adapter found".to_owned(),
                ),
                (wgpu::Backends::GL, "EGL not available".to_owned()),
            ]),
        };
        let text = e.to_string();
        assert!(text.starts_with("no wgpu adapter found (tried: vulkan: no suitable adapter found; gl: EGL not available)"), "{text}");
        assert!(text.contains("mesa-vulkan-drivers") && text.contains("WGPU_BACKEND=gl"));
        assert_eq!(describe_attempts(&[]), "no backends");
    }

    #[test]
    fn backend_order_prefers_vulkan_then_gl() {
        assert_eq!(backend_order(BackendChoice::Gl), vec![wgpu::Backends::GL]);
        assert_eq!(
            backend_order(BackendChoice::Vulkan),
            vec![wgpu::Backends::VULKAN]
        );
        if std::env::var_os("WGPU_BACKEND").is_none() {
            assert_eq!(
                backend_order(BackendChoice::Auto),
                vec![wgpu::Backends::VULKAN, wgpu::Backends::GL]
            );
        }
    }

    #[test]
    fn rgba_to_rgb_drops_padding_and_alpha() {
        let padded: Vec<u8> = (0..2 * 12).map(|i| i as u8).collect();
        // Two rows of width 2 with 4 bytes of padding each.
        let rgb = rgba_rows_to_rgb(&padded, 12, 2);
        assert_eq!(rgb, vec![0, 1, 2, 4, 5, 6, 12, 13, 14, 16, 17, 18]);
    }

    #[test]
    fn uniform_layouts_match_the_shader() {
        assert_eq!(size_of::<ViewGpu>(), 128 + 32 * MAX_LIGHTS);
        assert_eq!(size_of::<InstanceGpu>(), 112);
        assert_eq!(size_of::<MaterialGpu>(), 32);
    }
}

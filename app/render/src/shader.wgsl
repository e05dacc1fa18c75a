// Blinn-Phong with point lights and ambient, in world space and linear light. The colour
// target is an sRGB format, so the hardware encodes on write (and MSAA resolves in linear).

const MAX_LIGHTS: u32 = 8u;

struct Light {
    // xyz: position, world, metres; w: range, metres (contribution reaches 0 there).
    position_range: vec4<f32>,
    // rgb: linear colour × intensity; w unused.
    color: vec4<f32>,
}

struct ViewUniform {
    clip_from_world: mat4x4<f32>,
    camera_position_world: vec4<f32>,
    ambient: vec4<f32>,
    // xy: principal point in framebuffer pixels; z: 1 / (half diagonal)², w: strength.
    vignette: vec4<f32>,
    // x: light count.
    counts: vec4<u32>,
    lights: array<Light, MAX_LIGHTS>,
}

struct InstanceUniform {
    world_from_mesh: mat4x4<f32>,
    // Inverse transpose of the linear part (handles non-uniform scale).
    normal_from_mesh: mat3x3<f32>,
}

struct MaterialUniform {
    // rgb: linear base colour.
    base_color: vec4<f32>,
    // x: specular strength, y: shininess exponent.
    params: vec4<f32>,
}

@group(0) @binding(0) var<uniform> view: ViewUniform;
@group(1) @binding(0) var<uniform> instance: InstanceUniform;
@group(2) @binding(0) var<uniform> material: MaterialUniform;
@group(2) @binding(1) var albedo_texture: texture_2d<f32>;
@group(2) @binding(2) var albedo_sampler: sampler;

struct VertexIn {
    @location(0) position: vec3<f32>,
    @location(1) normal: vec3<f32>,
    @location(2) uv: vec2<f32>,
}

struct VertexOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) position_world: vec3<f32>,
    @location(1) normal_world: vec3<f32>,
    @location(2) uv: vec2<f32>,
}

@vertex
fn vs_main(v: VertexIn) -> VertexOut {
    var out: VertexOut;
    let world = instance.world_from_mesh * vec4<f32>(v.position, 1.0);
    out.clip = view.clip_from_world * world;
    out.position_world = world.xyz;
    out.normal_world = instance.normal_from_mesh * v.normal;
    out.uv = v.uv;
    return out;
}

@fragment
fn fs_main(in: VertexOut, @builtin(front_facing) front: bool) -> @location(0) vec4<f32> {
    // Double-sided surfaces seen from behind are lit as their back side.
    var n = normalize(in.normal_world);
    if !front {
        n = -n;
    }
    let to_eye = normalize(view.camera_position_world.xyz - in.position_world);
    let albedo = material.base_color.rgb * textureSample(albedo_texture, albedo_sampler, in.uv).rgb;
    let specular = material.params.x;
    let shininess = material.params.y;
    var color = view.ambient.rgb * albedo;
    let count = min(view.counts.x, MAX_LIGHTS);
    for (var i = 0u; i < count; i++) {
        let light = view.lights[i];
        let offset = light.position_range.xyz - in.position_world;
        let d2 = max(dot(offset, offset), 1e-8);
        let d = sqrt(d2);
        let l = offset / d;
        // Inverse square, windowed smoothly to zero at the light's range.
        let x = d / light.position_range.w;
        let window = clamp(1.0 - x * x * x * x, 0.0, 1.0);
        let attenuation = window * window / d2;
        let n_dot_l = max(dot(n, l), 0.0);
        let h = normalize(l + to_eye);
        let spec = select(0.0, specular * pow(max(dot(n, h), 0.0), shininess), n_dot_l > 0.0);
        color += light.color.rgb * attenuation * (albedo * n_dot_l + vec3<f32>(spec));
    }
    let r = in.clip.xy - view.vignette.xy;
    let r2 = dot(r, r) * view.vignette.z;
    let fall = 1.0 / (1.0 + view.vignette.w * r2);
    return vec4<f32>(color * fall * fall, 1.0);
}

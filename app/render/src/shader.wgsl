// Blinn-Phong with point lights and ambient, in world space and linear light. The colour
// target is an sRGB format, so the hardware encodes on write (and MSAA resolves in linear).

const MAX_LIGHTS: u32 = 8u;
// Lights actually used, fixed per pipeline so the light loop has a constant trip count
// (llvmpipe runs a dynamic-count loop several times slower).
override LIGHT_COUNT: u32 = 0u;
// Whether the material has a texture (sampling a blank one costs llvmpipe real time).
override HAS_TEXTURE: bool = true;

struct Light {
    // xyz: position, world, metres; w: 1 / range² (the contribution reaches 0 at range).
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
    // x: specular strength, y: shininess exponent × log2(e).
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
    // Packed into two vec4s (xyz + one uv component each): llvmpipe's triangle setup
    // costs per interpolated vec4.
    @location(0) position_world_u: vec4<f32>,
    @location(1) normal_world_v: vec4<f32>,
}

@vertex
fn vs_main(v: VertexIn) -> VertexOut {
    var out: VertexOut;
    let world = instance.world_from_mesh * vec4<f32>(v.position, 1.0);
    out.clip = view.clip_from_world * world;
    out.position_world_u = vec4<f32>(world.xyz, v.uv.x);
    out.normal_world_v = vec4<f32>(instance.normal_from_mesh * v.normal, v.uv.y);
    return out;
}

@fragment
fn fs_main(in: VertexOut, @builtin(front_facing) front: bool) -> @location(0) vec4<f32> {
    // Double-sided surfaces seen from behind are lit as their back side.
    let position_world = in.position_world_u.xyz;
    let uv = vec2<f32>(in.position_world_u.w, in.normal_world_v.w);
    var n = normalize(in.normal_world_v.xyz);
    if !front {
        n = -n;
    }
    let to_eye = normalize(view.camera_position_world.xyz - position_world);
    var albedo = material.base_color.rgb;
    if HAS_TEXTURE {
        albedo *= textureSample(albedo_texture, albedo_sampler, uv).rgb;
    }
    let specular = material.params.x;
    let shininess_log2e = material.params.y;
    var color = view.ambient.rgb * albedo;
    for (var i = 0u; i < min(LIGHT_COUNT, MAX_LIGHTS); i++) {
        let light = view.lights[i];
        let offset = light.position_range.xyz - position_world;
        let d2 = max(dot(offset, offset), 1e-8);
        let inv_d = inverseSqrt(d2);
        let l = offset * inv_d;
        // Inverse square, windowed smoothly to zero at the light's range: (1 − (d/range)⁴)².
        let x2 = d2 * light.position_range.w;
        let window = clamp(1.0 - x2 * x2, 0.0, 1.0);
        let attenuation = window * window * inv_d * inv_d;
        let n_dot_l = max(dot(n, l), 0.0);
        let h = normalize(l + to_eye);
        // exp(s·(x − 1)) for x^s: the same lobe near the peak, one exp2 instead of pow's
        // log2 and exp2 (a measurable share of llvmpipe's time).
        let lobe = exp2(shininess_log2e * (dot(n, h) - 1.0));
        let spec = select(0.0, specular * lobe, n_dot_l > 0.0);
        color += light.color.rgb * attenuation * (albedo * n_dot_l + vec3<f32>(spec));
    }
    let r = in.clip.xy - view.vignette.xy;
    let r2 = dot(r, r) * view.vignette.z;
    let fall = max(1.0 - view.vignette.w * r2, 0.0);
    return vec4<f32>(color * fall * fall, 1.0);
}


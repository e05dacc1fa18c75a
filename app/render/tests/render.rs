//! Renderer tests on the software rasterisers (lavapipe Vulkan, llvmpipe GL): projection
//! agreement with `PinholeIntrinsics::project`, depth ordering, determinism, multi-view
//! sizes, mesh updates and error reporting.

// Helpers outside #[test] functions fail loudly too.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::path::PathBuf;

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use srt_core::camera::{PinholeIntrinsics, PixelFormat};
use srt_core::frames::Pose;
use srt_core::png_file;
use srt_render::demo::DemoScene;
use srt_render::projection::look_at;
use srt_render::{
    BackendChoice, Image, Instance, Light, Material, Mesh, RenderError, Renderer, RendererOptions,
    Scene, View, shapes,
};

/// Both software backends, so neither path goes untested.
const BACKENDS: [BackendChoice; 2] = [BackendChoice::Gl, BackendChoice::Vulkan];

fn renderer(backend: BackendChoice, msaa_samples: u32) -> Renderer {
    Renderer::new(RendererOptions {
        msaa_samples,
        backend,
        ..Default::default()
    })
    .unwrap_or_else(|e| panic!("{e}"))
}

fn out_dir() -> PathBuf {
    let dir = std::env::temp_dir().join("srt-render-tests");
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn write_png(name: &str, image: &Image) {
    let path = out_dir().join(name);
    png_file::write(
        &path,
        image.width_px,
        image.height_px,
        PixelFormat::Rgb8,
        &image.rgb,
    )
    .unwrap();
}

/// Flat-lit scene: ambient 1 and no lights, so a white surface is exactly white.
fn flat_scene() -> Scene {
    Scene {
        instances: Vec::new(),
        lights: Vec::new(),
        ambient: [1.0; 3],
        background: [0.0; 3],
    }
}

fn odd_camera() -> (Pose, PinholeIntrinsics) {
    let world_from_camera = Isometry3::from_parts(
        Translation3::new(0.05, -0.02, 0.3),
        UnitQuaternion::from_axis_angle(
            &nalgebra::Unit::new_normalize(Vector3::new(0.3, -0.5, 0.8)),
            0.7,
        ),
    );
    let intrinsics = PinholeIntrinsics {
        fx_px: 310.0,
        fy_px: 265.0,
        cx_px: 137.3,
        cy_px: 88.6,
        width_px: 320,
        height_px: 200,
    };
    (world_from_camera, intrinsics)
}

/// Intensity-weighted centroids of the 4-connected bright blobs (red channel > threshold).
fn blobs(image: &Image, threshold: u8) -> Vec<(f64, f64)> {
    let (w, h) = (image.width_px as usize, image.height_px as usize);
    let red = |x: usize, y: usize| image.rgb[(y * w + x) * 3];
    let mut seen = vec![false; w * h];
    let mut out = Vec::new();
    for start in 0..w * h {
        if seen[start] || red(start % w, start / w) <= threshold {
            continue;
        }
        let (mut sum, mut sx, mut sy) = (0.0, 0.0, 0.0);
        let mut stack = vec![start];
        seen[start] = true;
        while let Some(k) = stack.pop() {
            let (x, y) = (k % w, k / w);
            let weight = f64::from(red(x, y));
            sum += weight;
            sx += weight * x as f64;
            sy += weight * y as f64;
            let mut push = |xx: usize, yy: usize| {
                let kk = yy * w + xx;
                if !seen[kk] && red(xx, yy) > threshold {
                    seen[kk] = true;
                    stack.push(kk);
                }
            };
            if x > 0 {
                push(x - 1, y);
            }
            if x + 1 < w {
                push(x + 1, y);
            }
            if y > 0 {
                push(x, y - 1);
            }
            if y + 1 < h {
                push(x, y + 1);
            }
        }
        out.push((sx / sum, sy / sum));
    }
    out
}

fn check_projection(backend: BackendChoice, msaa_samples: u32) {
    let mut r = renderer(backend, msaa_samples);
    let sphere = r.create_mesh(&shapes::uv_sphere(0.0012, 32)).unwrap();
    let white = r.create_material(&Material::matte([1.0; 3])).unwrap();
    let (world_from_camera, k) = odd_camera();
    // Chosen in the image (pixel, depth), then taken to the world through the camera pose.
    let targets = [
        (40.2, 30.7, 0.10),
        (250.6, 150.2, 0.15),
        (137.3, 88.6, 0.12),
        (300.1, 20.4, 0.08),
        (20.5, 180.3, 0.2),
        (180.8, 60.1, 0.3),
    ];
    let mut scene = flat_scene();
    let mut world_points = Vec::new();
    for (u, v, z) in targets {
        let in_camera = Point3::new((u - k.cx_px) * z / k.fx_px, (v - k.cy_px) * z / k.fy_px, z);
        let world = world_from_camera * in_camera;
        world_points.push(world);
        scene.instances.push(Instance::new(
            sphere,
            white,
            Isometry3::from_parts(Translation3::from(world.coords), UnitQuaternion::identity()),
        ));
    }
    let image = r
        .render(&scene, &[View::new(world_from_camera, k)])
        .unwrap()
        .remove(0);
    write_png(
        &format!("projection_{backend:?}_msaa{msaa_samples}.png"),
        &image,
    );
    let found = blobs(&image, 40);
    assert_eq!(
        found.len(),
        targets.len(),
        "{}: blobs {found:?}",
        r.adapter_description()
    );
    for world in &world_points {
        let in_camera = world_from_camera.inverse() * world;
        let expected = k.project(&in_camera).unwrap();
        let (bx, by) = found
            .iter()
            .copied()
            .min_by(|a, b| {
                let da = (a.0 - expected.x).hypot(a.1 - expected.y);
                let db = (b.0 - expected.x).hypot(b.1 - expected.y);
                da.total_cmp(&db)
            })
            .unwrap();
        let error = (bx - expected.x).hypot(by - expected.y);
        // Deterministic rasterisation: the margins cover binarisation at the blob edges;
        // a half-pixel convention error (0.5 px) fails both.
        let tolerance_px = if msaa_samples == 4 { 0.25 } else { 0.4 };
        assert!(
            error < tolerance_px,
            "{} msaa {msaa_samples}: blob at ({bx:.2}, {by:.2}), projected ({:.2}, {:.2}), \
             error {error:.3} px",
            r.adapter_description(),
            expected.x,
            expected.y
        );
        // Camera x < 0 is the image's left half, y < 0 its top half (cx, cy are left of
        // and above the image centre here).
        if in_camera.x < 0.0 {
            assert!(bx < f64::from(k.width_px) / 2.0);
        }
        if in_camera.y < 0.0 {
            assert!(by < f64::from(k.height_px) / 2.0);
        }
    }
}

#[test]
fn projection_agrees_with_pinhole_intrinsics_on_vulkan() {
    check_projection(BackendChoice::Vulkan, 1);
    check_projection(BackendChoice::Vulkan, 4);
}

#[test]
fn projection_agrees_with_pinhole_intrinsics_on_gl() {
    check_projection(BackendChoice::Gl, 1);
}

#[test]
fn left_and_top_of_the_camera_are_left_and_top_of_the_image() {
    let mut r = renderer(BackendChoice::Auto, 1);
    let sphere = r.create_mesh(&shapes::uv_sphere(0.004, 24)).unwrap();
    let red = r
        .create_material(&Material::matte([1.0, 0.0, 0.0]))
        .unwrap();
    let green = r
        .create_material(&Material::matte([0.0, 1.0, 0.0]))
        .unwrap();
    let (world_from_camera, k) = odd_camera();
    let k = PinholeIntrinsics {
        cx_px: 160.0,
        cy_px: 100.0,
        ..k
    };
    let place = |p: Point3<f64>| {
        let w = world_from_camera * p;
        Isometry3::from_parts(Translation3::from(w.coords), UnitQuaternion::identity())
    };
    let mut scene = flat_scene();
    // Red at camera x < 0 (left), green at camera y < 0 (up).
    scene.instances.push(Instance::new(
        sphere,
        red,
        place(Point3::new(-0.03, 0.0, 0.15)),
    ));
    scene.instances.push(Instance::new(
        sphere,
        green,
        place(Point3::new(0.0, -0.03, 0.15)),
    ));
    let image = r
        .render(&scene, &[View::new(world_from_camera, k)])
        .unwrap()
        .remove(0);
    let mut red_x = Vec::new();
    let mut green_y = Vec::new();
    for y in 0..image.height_px {
        for x in 0..image.width_px {
            let [r8, g8, _] = image.pixel(x, y).unwrap();
            if r8 > 128 {
                red_x.push(x);
            }
            if g8 > 128 {
                green_y.push(y);
            }
        }
    }
    assert!(!red_x.is_empty() && red_x.iter().all(|&x| x < image.width_px / 2));
    assert!(!green_y.is_empty() && green_y.iter().all(|&y| y < image.height_px / 2));
}

#[test]
fn nearer_surfaces_occlude_farther_ones_in_any_draw_order() {
    for backend in BACKENDS {
        nearer_surfaces_occlude_farther_ones_in_any_draw_order_on(backend);
    }
}

fn nearer_surfaces_occlude_farther_ones_in_any_draw_order_on(backend: BackendChoice) {
    let mut r = renderer(backend, 1);
    let sphere = r.create_mesh(&shapes::uv_sphere(1.0, 32)).unwrap();
    let red = r
        .create_material(&Material::matte([1.0, 0.0, 0.0]))
        .unwrap();
    let blue = r
        .create_material(&Material::matte([0.0, 0.0, 1.0]))
        .unwrap();
    let k = PinholeIntrinsics {
        fx_px: 200.0,
        fy_px: 200.0,
        cx_px: 99.5,
        cy_px: 99.5,
        width_px: 200,
        height_px: 200,
    };
    let camera = look_at(
        &Point3::new(0.0, -0.2, 0.1),
        &Point3::new(0.0, 0.0, 0.0),
        &Vector3::z(),
    )
    .unwrap();
    let along = |d: f64| {
        let p = camera * Point3::new(0.0, 0.0, d);
        Isometry3::from_parts(Translation3::from(p.coords), UnitQuaternion::identity())
    };
    let near = Instance {
        scale: [0.01; 3],
        ..Instance::new(sphere, red, along(0.1))
    };
    let far = Instance {
        scale: [0.03; 3],
        ..Instance::new(sphere, blue, along(0.2))
    };
    for order in [vec![near, far], vec![far, near]] {
        let scene = Scene {
            instances: order,
            ..flat_scene()
        };
        let image = r.render(&scene, &[View::new(camera, k)]).unwrap().remove(0);
        // Centre: the near red sphere (radius ≈ 20 px); 25 px out: only the far blue one (≈ 30 px).
        assert_eq!(image.pixel(100, 100).unwrap(), [255, 0, 0]);
        assert_eq!(image.pixel(125, 100).unwrap(), [0, 0, 255]);
        assert_eq!(image.pixel(2, 2).unwrap(), [0, 0, 0]);
    }
    // Behind the camera or beyond the far plane: nothing drawn.
    let scene = Scene {
        instances: vec![Instance {
            scale: [0.01; 3],
            ..Instance::new(sphere, red, along(-0.1))
        }],
        ..flat_scene()
    };
    let view = View {
        far_m: 0.15,
        ..View::new(camera, k)
    };
    let image = r.render(&scene, &[view]).unwrap().remove(0);
    assert!(image.rgb.iter().all(|&c| c == 0));
}

#[test]
fn renders_are_byte_identical() {
    for backend in BACKENDS {
        renders_are_byte_identical_on(backend);
    }
}

fn renders_are_byte_identical_on(backend: BackendChoice) {
    for msaa in [1, 4] {
        let mut a = renderer(backend, msaa);
        let mut demo_a = DemoScene::new(&mut a).unwrap();
        demo_a.update(&mut a, 0.4).unwrap();
        let views = demo_a.views((320, 256), (160, 120));
        let first = a.render(demo_a.scene(), &views).unwrap();
        let second = a.render(demo_a.scene(), &views).unwrap();
        assert!(first == second, "same renderer, msaa {msaa}");
        // A fresh renderer and a mesh round trip through another time give the same bytes.
        let mut b = renderer(backend, msaa);
        let mut demo_b = DemoScene::new(&mut b).unwrap();
        demo_b.update(&mut b, 1.3).unwrap();
        demo_b.update(&mut b, 0.4).unwrap();
        let third = b.render(demo_b.scene(), &views).unwrap();
        assert!(first == third, "fresh renderer, msaa {msaa}");
        if msaa == 4 {
            write_png(
                &format!("demo_endoscope_left_{backend:?}_msaa4.png"),
                &first[0],
            );
            write_png(&format!("demo_wrist_psm1_{backend:?}_msaa4.png"), &first[2]);
        }
        // And the scene is not blank: the pad is pink, the background dark.
        let [r8, g8, b8] = first[0].pixel(160, 160).unwrap();
        assert!(r8 > g8 + 30 && r8 > b8 + 30, "centre {r8} {g8} {b8}");
    }
}

#[test]
fn views_of_different_sizes_render_in_one_call() {
    for backend in BACKENDS {
        views_of_different_sizes_render_in_one_call_on(backend);
    }
}

fn views_of_different_sizes_render_in_one_call_on(backend: BackendChoice) {
    let mut r = renderer(backend, 1);
    let sphere = r.create_mesh(&shapes::uv_sphere(0.01, 24)).unwrap();
    let colors = [
        [1.0, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        [0.0, 0.0, 1.0],
        [1.0, 1.0, 0.0],
    ];
    let mut scene = Scene {
        background: [0.5, 0.25, 1.0],
        ..flat_scene()
    };
    let mut views = Vec::new();
    // Widths chosen so rows need padding to 256 bytes (300·4, 17·4, 1·4).
    let sizes = [(64, 48), (300, 17), (1, 1), (224, 224)];
    for (i, (&color, &(w, h))) in colors.iter().zip(&sizes).enumerate() {
        let material = r.create_material(&Material::matte(color)).unwrap();
        let centre = Point3::new(i as f64 * 0.5, 0.0, 0.0);
        scene.instances.push(Instance::new(
            sphere,
            material,
            Isometry3::from_parts(
                Translation3::from(centre.coords),
                UnitQuaternion::identity(),
            ),
        ));
        let k = PinholeIntrinsics {
            fx_px: 100.0,
            fy_px: 100.0,
            cx_px: (f64::from(w) - 1.0) / 2.0,
            cy_px: (f64::from(h) - 1.0) / 2.0,
            width_px: w,
            height_px: h,
        };
        let camera = look_at(
            &(centre + Vector3::new(0.0, -0.1, 0.0)),
            &centre,
            &Vector3::z(),
        )
        .unwrap();
        views.push(View::new(camera, k));
    }
    let expected_bytes = colors.map(|c| c.map(|x| (x * 255.0) as u8));
    for round in 0..2 {
        let images = r.render(&scene, &views).unwrap();
        assert_eq!(images.len(), views.len());
        for (i, (image, &(w, h))) in images.iter().zip(&sizes).enumerate() {
            assert_eq!((image.width_px, image.height_px), (w, h));
            assert_eq!(image.rgb.len(), (w * h * 3) as usize);
            // Each view sees its own sphere at its centre (per-view uniforms are distinct).
            assert_eq!(
                image.pixel(w / 2, h / 2).unwrap(),
                expected_bytes[i],
                "view {i}"
            );
            if w > 8 {
                let [r8, g8, b8] = image.pixel(0, 0).unwrap();
                assert!(r8.abs_diff(128) <= 1 && g8.abs_diff(64) <= 1 && b8 == 255);
            }
        }
        // Second round: reversed order and sizes, so every target is re-created.
        if round == 0 {
            let images = r
                .render(&scene, &views.iter().rev().copied().collect::<Vec<_>>())
                .unwrap();
            for (image, &(w, h)) in images.iter().zip(sizes.iter().rev()) {
                assert_eq!((image.width_px, image.height_px), (w, h));
            }
        }
    }
    assert!(r.render(&scene, &[]).unwrap().is_empty());
}

#[test]
fn update_mesh_handles_growing_shrinking_and_empty_meshes() {
    for backend in BACKENDS {
        update_mesh_handles_growing_shrinking_and_empty_meshes_on(backend);
    }
}

fn update_mesh_handles_growing_shrinking_and_empty_meshes_on(backend: BackendChoice) {
    let mut r = renderer(backend, 1);
    let white = r
        .create_material(&Material::matte([1.0; 3]).double_sided())
        .unwrap();
    let k = PinholeIntrinsics {
        fx_px: 100.0,
        fy_px: 100.0,
        cx_px: 49.5,
        cy_px: 49.5,
        width_px: 100,
        height_px: 100,
    };
    // Looking down −z at the z = 0 plane from 10 cm.
    let camera = look_at(
        &Point3::new(0.0, 0.0, 0.1),
        &Point3::origin(),
        &Vector3::y(),
    )
    .unwrap();
    let off_centre = shapes::plane(0.005, 0.005, 1.0).translated([0.03, 0.0, 0.0]);
    let handle = r.create_mesh(&off_centre).unwrap();
    let scene = Scene {
        instances: vec![Instance::new(handle, white, Pose::identity())],
        ..flat_scene()
    };
    let view = View::new(camera, k);
    let centre = |r: &mut Renderer| r.render(&scene, &[view]).unwrap()[0].pixel(50, 50).unwrap();
    assert_eq!(centre(&mut r), [0, 0, 0]);

    // Grow: a 20 × 20 sheet over the centre (400 vertices instead of 4).
    let grid =
        shapes::grid_surface(20, 20, &shapes::flat_grid_positions(20, 20, 0.01, 0.01)).unwrap();
    r.update_mesh(handle, &grid).unwrap();
    assert_eq!(centre(&mut r), [255, 255, 255]);
    let grown = r.render(&scene, &[view]).unwrap();
    let fresh = r.create_mesh(&grid).unwrap();
    let fresh_scene = Scene {
        instances: vec![Instance::new(fresh, white, Pose::identity())],
        ..flat_scene()
    };
    assert!(grown == r.render(&fresh_scene, &[view]).unwrap());

    // Shrink back into the existing buffers: a single triangle off centre.
    let triangle = Mesh {
        positions: vec![[0.02, 0.0, 0.0], [0.03, 0.0, 0.0], [0.02, 0.01, 0.0]],
        normals: vec![[0.0, 0.0, 1.0]; 3],
        uvs: vec![[0.0; 2]; 3],
        indices: vec![0, 1, 2],
    };
    r.update_mesh(handle, &triangle).unwrap();
    let image = r.render(&scene, &[view]).unwrap().remove(0);
    assert_eq!(image.pixel(50, 50).unwrap(), [0, 0, 0]);
    // (0.023, 0.002) projects to about (72.5, 47.5): covered by the triangle.
    assert_eq!(image.pixel(72, 47).unwrap(), [255, 255, 255]);

    // Empty: nothing drawn, and growing again afterwards works.
    r.update_mesh(handle, &Mesh::default()).unwrap();
    let image = r.render(&scene, &[view]).unwrap().remove(0);
    assert!(image.rgb.iter().all(|&c| c == 0));
    r.update_mesh(handle, &grid).unwrap();
    assert_eq!(centre(&mut r), [255, 255, 255]);

    // The rope case: per-frame tubes of changing length.
    for n in [2usize, 50, 10, 200] {
        let polyline: Vec<[f32; 3]> = (0..n)
            .map(|i| [-0.02 + 0.04 * i as f32 / (n - 1) as f32, 0.0, 0.0])
            .collect();
        r.update_mesh(handle, &shapes::tube(&polyline, 0.002, 8))
            .unwrap();
        assert_eq!(centre(&mut r), [255, 255, 255], "tube of {n} points");
    }
}

#[test]
fn lights_shade_by_distance_and_angle() {
    for backend in BACKENDS {
        lights_shade_by_distance_and_angle_on(backend);
    }
}

fn lights_shade_by_distance_and_angle_on(backend: BackendChoice) {
    let mut r = renderer(backend, 1);
    let plane = r.create_mesh(&shapes::plane(0.2, 0.2, 1.0)).unwrap();
    let white = r.create_material(&Material::matte([1.0; 3])).unwrap();
    let k = PinholeIntrinsics {
        fx_px: 100.0,
        fy_px: 100.0,
        cx_px: 49.5,
        cy_px: 49.5,
        width_px: 100,
        height_px: 100,
    };
    let camera = look_at(
        &Point3::new(0.0, 0.0, 0.1),
        &Point3::origin(),
        &Vector3::y(),
    )
    .unwrap();
    let light = |z: f64| Light {
        position_world: Point3::new(0.0, 0.0, z),
        color: [1.0; 3],
        intensity: 0.002,
        range_m: 1.0,
    };
    let render = |r: &mut Renderer, lights: Vec<Light>| {
        let scene = Scene {
            instances: vec![Instance::new(plane, white, Pose::identity())],
            lights,
            ambient: [0.0; 3],
            background: [0.0; 3],
        };
        r.render(&scene, &[View::new(camera, k)]).unwrap().remove(0)
    };
    let near = render(&mut r, vec![light(0.05)]);
    let far = render(&mut r, vec![light(0.1)]);
    let centre = |i: &Image| i.pixel(50, 50).unwrap()[0];
    assert!(
        centre(&near) > centre(&far) + 20,
        "{} {}",
        centre(&near),
        centre(&far)
    );
    // Off-axis points are dimmer (farther and at a grazing angle).
    assert!(near.pixel(95, 50).unwrap()[0] < centre(&near));
    // A light under the plane does not light its top (back-face culling keeps the top).
    let under = render(&mut r, vec![light(-0.05)]);
    assert_eq!(centre(&under), 0);
}

#[test]
fn errors_say_what_went_wrong() {
    let e = Renderer::new(RendererOptions {
        msaa_samples: 3,
        ..Default::default()
    })
    .err()
    .unwrap();
    assert_eq!(
        e.to_string(),
        "invalid renderer options: msaa_samples must be 1 or 4, got 3"
    );

    let mut r = renderer(BackendChoice::Auto, 1);
    let mesh = r.create_mesh(&shapes::uv_sphere(0.01, 8)).unwrap();
    let material = r.create_material(&Material::default()).unwrap();
    let (pose, k) = odd_camera();
    let bad_view = View::new(pose, PinholeIntrinsics { width_px: 0, ..k });
    let e = r
        .render(&flat_scene(), &[View::new(pose, k), bad_view])
        .unwrap_err();
    assert!(
        matches!(e, RenderError::InvalidView { index: 1, .. }),
        "{e}"
    );
    assert!(e.to_string().contains("image size 0 × 200 px"), "{e}");
    let e = r
        .render(
            &flat_scene(),
            &[View {
                near_m: 0.0,
                ..View::new(pose, k)
            }],
        )
        .unwrap_err();
    assert!(e.to_string().contains("near_m"), "{e}");

    // A handle from another renderer with more meshes.
    let mut other = renderer(BackendChoice::Auto, 1);
    for _ in 0..3 {
        other.create_mesh(&shapes::uv_sphere(0.01, 8)).unwrap();
    }
    let foreign = other.create_mesh(&shapes::uv_sphere(0.01, 8)).unwrap();
    let scene = Scene {
        instances: vec![Instance::new(foreign, material, Pose::identity())],
        ..flat_scene()
    };
    let e = r.render(&scene, &[View::new(pose, k)]).unwrap_err();
    assert_eq!(
        e.to_string(),
        "unknown mesh handle 3 (this renderer has 1 meshes)"
    );

    let light = Light {
        position_world: Point3::origin(),
        color: [1.0; 3],
        intensity: 1.0,
        range_m: 1.0,
    };
    let scene = Scene {
        instances: vec![Instance::new(mesh, material, Pose::identity())],
        lights: vec![light; 9],
        ..flat_scene()
    };
    let e = r.render(&scene, &[View::new(pose, k)]).unwrap_err();
    assert_eq!(
        e.to_string(),
        "invalid scene: 9 lights, at most 8 are supported"
    );

    let scene = Scene {
        instances: vec![Instance {
            scale: [1.0, 0.0, 1.0],
            ..Instance::new(mesh, material, Pose::identity())
        }],
        ..flat_scene()
    };
    assert!(r.render(&scene, &[View::new(pose, k)]).is_err());

    let broken = Mesh {
        indices: vec![0, 1, 2],
        ..Mesh::default()
    };
    let e = r.create_mesh(&broken).unwrap_err();
    assert!(e.to_string().starts_with("invalid mesh: index 0"), "{e}");
    assert!(r.update_mesh(foreign, &Mesh::default()).is_err());
    assert!(
        r.create_material(&Material {
            shininess: f32::NAN,
            ..Material::default()
        })
        .is_err()
    );
}

/// Runs in a child process (see below) where no Vulkan driver can be found.
#[test]
fn child_without_vulkan_driver() {
    if std::env::var_os("SRT_RENDER_EXPECT_NO_ADAPTER").is_none() {
        return;
    }
    let e = Renderer::new(RendererOptions::default()).err().unwrap();
    let text = e.to_string();
    assert!(matches!(e, RenderError::NoAdapter { .. }), "{text}");
    assert!(
        text.starts_with("no wgpu adapter found (tried: vulkan: "),
        "{text}"
    );
    assert!(text.contains("install mesa-vulkan-drivers"), "{text}");
}

#[test]
fn a_missing_vulkan_driver_gives_a_clear_error() {
    // As on a machine without mesa-vulkan-drivers: the Vulkan loader finds no driver.
    let output = std::process::Command::new(std::env::current_exe().unwrap())
        .args([
            "--exact",
            "child_without_vulkan_driver",
            "--nocapture",
            "--test-threads=1",
        ])
        .env("SRT_RENDER_EXPECT_NO_ADAPTER", "1")
        .env("WGPU_BACKEND", "vulkan")
        .env("VK_ICD_FILENAMES", "/nonexistent/icd.json")
        .env("VK_DRIVER_FILES", "/nonexistent/icd.json")
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(
        output.status.success() && stdout.contains("1 passed"),
        "child failed:\n{stdout}\n{}",
        String::from_utf8_lossy(&output.stderr)
    );
}

#[test]
fn renderer_can_move_to_a_render_thread() {
    fn assert_send<T: Send>() {}
    assert_send::<Renderer>();
    let handle = std::thread::spawn(|| {
        let mut r = renderer(BackendChoice::Auto, 1);
        let (pose, k) = odd_camera();
        r.render(&flat_scene(), &[View::new(pose, k)])
            .unwrap()
            .len()
    });
    assert_eq!(handle.join().unwrap(), 1);
}

/// Runs in a child process (see below) where no Vulkan driver can be found.
#[test]
fn child_falls_back_to_gl() {
    if std::env::var_os("SRT_RENDER_EXPECT_GL_FALLBACK").is_none() {
        return;
    }
    let r = Renderer::new(RendererOptions::default()).unwrap();
    assert_eq!(
        r.backend(),
        wgpu::Backend::Gl,
        "{}",
        r.adapter_description()
    );
}

#[test]
fn without_a_vulkan_driver_auto_falls_back_to_gl() {
    let mut child = std::process::Command::new(std::env::current_exe().unwrap());
    child
        .args([
            "--exact",
            "child_falls_back_to_gl",
            "--nocapture",
            "--test-threads=1",
        ])
        .env("SRT_RENDER_EXPECT_GL_FALLBACK", "1")
        .env_remove("WGPU_BACKEND")
        .env("VK_ICD_FILENAMES", "/nonexistent/icd.json")
        .env("VK_DRIVER_FILES", "/nonexistent/icd.json");
    let output = child.output().unwrap();
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(
        output.status.success() && stdout.contains("1 passed"),
        "child failed:\n{stdout}\n{}",
        String::from_utf8_lossy(&output.stderr)
    );
}

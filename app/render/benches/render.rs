//! Render + readback of the demo scene's four cameras, per backend and MSAA setting:
//! - `four_224`: four 224×224 views (the policy's input size), with the suture tube and the
//!   pad surface updated every frame;
//! - `default`: two 1280×1024 endoscope views and two 640×480 wrist views, same updates.
//!
//! Select with e.g. `cargo bench -p srt-render -- four_224/vulkan`.

use criterion::{Criterion, criterion_group, criterion_main};
use srt_render::demo::DemoScene;
use srt_render::{BackendChoice, Renderer, RendererOptions};

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("render");
    // Ten samples (criterion's minimum) keep the 4× MSAA default-resolution cases short in CI.
    group.sample_size(10);
    for (backend, backend_name) in [(BackendChoice::Vulkan, "vulkan"), (BackendChoice::Gl, "gl")] {
        for msaa_samples in [1, 4] {
            let mut renderer = match Renderer::new(RendererOptions {
                msaa_samples,
                backend,
                ..Default::default()
            }) {
                Ok(r) => r,
                Err(e) => {
                    eprintln!("skipping {backend_name}: {e}");
                    continue;
                }
            };
            let Ok(mut demo) = DemoScene::new(&mut renderer) else {
                eprintln!("skipping {backend_name}: demo scene failed");
                continue;
            };
            eprintln!(
                "{}; {} instances, {} triangles per view",
                renderer.adapter_description(),
                demo.scene().instances.len(),
                demo.triangle_count()
            );
            for (case, endoscope_px, wrist_px) in [
                ("four_224", (224, 224), (224, 224)),
                ("default", (1280, 1024), (640, 480)),
            ] {
                let views = demo.views(endoscope_px, wrist_px);
                let mut t = 0.0f32;
                group.bench_function(format!("{case}/{backend_name}/msaa{msaa_samples}"), |b| {
                    b.iter(|| {
                        t += 0.01;
                        demo.update(&mut renderer, t).ok();
                        renderer.render(demo.scene(), &views).ok()
                    });
                });
            }
        }
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);

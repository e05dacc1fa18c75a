//! Renders the demo scene from all four cameras and writes PNGs to /tmp (or the directory
//! given as the first argument).
//!
//! `cargo run -p srt-render --release --example render_demo [DIR] [--msaa]`

use std::path::{Path, PathBuf};

use srt_core::camera::PixelFormat;
use srt_core::png_file;

use srt_render::demo::DemoScene;
use srt_render::{Image, Renderer, RendererOptions};

fn write_png(path: &Path, image: &Image) -> Result<(), Box<dyn std::error::Error>> {
    png_file::write(
        path,
        image.width_px,
        image.height_px,
        PixelFormat::Rgb8,
        &image.rgb,
    )?;
    Ok(())
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let msaa = args.iter().any(|a| a == "--msaa");
    let dir = args
        .iter()
        .find(|a| !a.starts_with("--"))
        .map_or_else(|| PathBuf::from("/tmp"), PathBuf::from);
    let mut renderer = Renderer::new(RendererOptions {
        msaa_samples: if msaa { 4 } else { 1 },
        ..Default::default()
    })?;
    let demo = DemoScene::new(&mut renderer)?;
    let views = demo.views((1280, 1024), (640, 480));
    let started = std::time::Instant::now();
    let images = renderer.render(demo.scene(), &views)?;
    let elapsed = started.elapsed();
    let names = [
        "endoscope_left",
        "endoscope_right",
        "wrist_psm1",
        "wrist_psm2",
    ];
    for (name, image) in names.iter().zip(&images) {
        let path = dir.join(format!("srt_render_{name}.png"));
        write_png(&path, image)?;
        eprintln!("wrote {}", path.display());
    }
    eprintln!(
        "{} ({} triangles, first render {:.1} ms)",
        renderer.adapter_description(),
        demo.triangle_count(),
        elapsed.as_secs_f64() * 1e3
    );
    Ok(())
}

//! Times render + readback of the demo scene's four cameras (no criterion, for profiling).
//!
//! `cargo run -p srt-render --release --example render_timing -- [frames] [w h ww wh] [--gl] [--msaa] [--no-warm-malloc]`

use std::time::Instant;

use srt_render::demo::DemoScene;
use srt_render::{BackendChoice, Renderer, RendererOptions};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let numbers: Vec<u32> = args.iter().filter_map(|a| a.parse().ok()).collect();
    let frames = numbers.first().copied().unwrap_or(100);
    let (ew, eh, ww, wh) = match numbers.get(1..5) {
        Some(&[a, b, c, d]) => (a, b, c, d),
        _ => (224, 224, 224, 224),
    };
    let mut renderer = Renderer::new(RendererOptions {
        msaa_samples: if args.iter().any(|a| a == "--msaa") {
            4
        } else {
            1
        },
        backend: if args.iter().any(|a| a == "--gl") {
            BackendChoice::Gl
        } else {
            BackendChoice::Auto
        },
        warm_malloc: !args.iter().any(|a| a == "--no-warm-malloc"),
    })?;
    let mut demo = DemoScene::new(&mut renderer)?;
    let mut views = demo.views((ew, eh), (ww, wh));
    if let Ok(n) = std::env::var("VIEWS") {
        views.truncate(n.parse()?);
    }
    // Warm up: pipelines for this light count, targets, readback buffer.
    for i in 0..5 {
        demo.update(&mut renderer, i as f32 * 0.01)?;
        renderer.render(demo.scene(), &views)?;
    }
    let mut times = Vec::new();
    let cpu_before = cpu_ms();
    for i in 0..frames {
        let start = Instant::now();
        demo.update(&mut renderer, i as f32 * 0.01)?;
        let updated = start.elapsed();
        renderer.render(demo.scene(), &views)?;
        times.push((
            updated.as_secs_f64() * 1e3,
            start.elapsed().as_secs_f64() * 1e3,
        ));
    }
    let cpu_per_frame = (cpu_ms() - cpu_before) / f64::from(frames);
    times.sort_by(|a, b| a.1.total_cmp(&b.1));
    let (update, total) = times[times.len() / 2];
    eprintln!(
        "{}: {ew}x{eh} x2 + {ww}x{wh} x2, median {total:.2} ms per frame (update {update:.2} ms), \
         process CPU {cpu_per_frame:.2} ms per frame",
        renderer.adapter_description()
    );
    Ok(())
}

/// User + system CPU time of this process so far (all threads), from /proc, milliseconds.
fn cpu_ms() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    // Fields after the command name (which is in parentheses): utime is the 14th overall.
    let after = stat.rsplit(')').next().unwrap_or("");
    let fields: Vec<&str> = after.split_whitespace().collect();
    let ticks = |i: usize| {
        fields
            .get(i)
            .and_then(|f| f.parse::<f64>().ok())
            .unwrap_or(0.0)
    };
    (ticks(11) + ticks(12)) * 10.0
}

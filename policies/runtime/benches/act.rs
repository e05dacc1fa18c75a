//! Full-size policy inference on this machine, one query at a time, every engine in one run
//! with the same thread count, **interleaved**: each round runs one query on every engine
//! (in an order that rotates from round to round, 50 ms apart), so a slow spell of this
//! noisy machine falls on the whole round, and each engine's ratio is the median over rounds
//! of its time over PyTorch fp32's time in the same round.
//!
//! - ACT (paper size: ResNet-18, hidden 512, 4+7 layers, FFN 3200, 8 heads, chunk 100):
//!   - the Python peers, served by `policies/tools/bench_peers.py`: PyTorch eager fp32 (the
//!     baseline), PyTorch bf16 autocast, OpenVINO's own runtime in bf16;
//!   - ONNX Runtime from Rust in fp32 on its CPU provider (this process, the `onnxruntime`
//!     wheel's library);
//!   - ONNX Runtime from Rust in fp32 on the `OpenVINO` provider, and the console's fastest
//!     path (the same network with its convolutions and linear layers in static int8,
//!     calibrated on simulator frames by `policies/tools/make_fast_bundle.sh`, the rest in
//!     bf16, on `OpenVINO`), both served by a child process of this bench, which loads the
//!     `onnxruntime-openvino` build (`setup.sh --openvino`). The child also measures the
//!     fastest path's decoded difference from fp32 (CPU provider) in mm and degrees, on the
//!     parity input and on 12 held-out rendered simulator observations (other scenes and
//!     moments than the calibration's), preprocessed as the console does;
//! - preprocessing of the four native frames (2 × 1280×1024, 2 × 640×480) into the input
//!   tensor, on one thread and on the bench's thread count, and decoding a chunk;
//! - Diffusion Policy (paper size) at 10 and 100 DDIM steps.
//!
//! `cargo bench -p srt-policy --bench act` (`SRT_BENCH_THREADS`, default 2;
//! `SRT_BENCH_ENGINES`, a comma-separated subset of `pytorch_fp32`, `pytorch_bf16`,
//! `openvino_bf16`, `ort_local`, `ort_openvino_fp32`, `fastest`; `SRT_BENCH_PYTHON`, the
//! Python with PyTorch, `.venv/bin/python` by default;
//! `SRT_BENCH_ITERS`, rounds, default 15; `SRT_BENCH_PROVIDER` = `cuda` or `tensor_rt` runs
//! this process's ort on a GPU, with the `onnxruntime-gpu` wheel's library in
//! `SRT_ORT_DYLIB`). The paper-size bundles are exported into `target/policies/` on first
//! use; that and the peers need `policies/tools/setup.sh --export --openvino`. Arguments
//! criterion passes are ignored.

#![allow(
    missing_docs,
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::print_stdout,
    clippy::print_stderr
)]

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, ChildStdout, Command, Stdio};
use std::sync::Arc;
use std::time::{Duration, Instant};

use serde_json::{Value, json};
use srt_core::camera::{CameraFrame, CameraId, PixelFormat};
use srt_core::frames::{Bimanual, Pose};
use srt_core::time::Timestamp;
use srt_policy::PolicyBundle;
use srt_policy::parity::{parity_input, read_f32_file};
use srt_policy::preprocess::Preprocessor;
use srt_policy::runtime::{Provider, RuntimeOptions};

/// The project: `SRT_PROJECT_DIR` (a binary carried to another machine), or where it was built.
fn root() -> PathBuf {
    std::env::var_os(srt_policy::runtime::ENV_PROJECT_DIR).map_or_else(
        || Path::new(env!("CARGO_MANIFEST_DIR")).join("../.."),
        PathBuf::from,
    )
}

/// The Python with PyTorch: `SRT_BENCH_PYTHON`, or the project's `.venv/`.
fn python() -> PathBuf {
    std::env::var_os("SRT_BENCH_PYTHON")
        .map_or_else(|| root().join(".venv/bin/python"), PathBuf::from)
}

/// Whether the run includes engine `key` (`SRT_BENCH_ENGINES=key,key,..`; all by default).
fn wanted(key: &str) -> bool {
    std::env::var("SRT_BENCH_ENGINES").map_or(true, |v| v.split(',').any(|k| k.trim() == key))
}

fn policies() -> PathBuf {
    root().join("target/policies")
}

fn env_usize(name: &str, default: usize) -> usize {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn provider() -> Provider {
    std::env::var("SRT_BENCH_PROVIDER")
        .ok()
        .and_then(|p| Provider::from_id(&p))
        .unwrap_or(Provider::Cpu)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn time_ms(iters: usize, warmup: usize, mut f: impl FnMut()) -> f64 {
    for _ in 0..warmup {
        f();
    }
    median(
        (0..iters)
            .map(|_| {
                let t = Instant::now();
                f();
                t.elapsed().as_secs_f64() * 1000.0
            })
            .collect(),
    )
}

/// The paper-size bundle `name` of `kind`, exported on first use.
fn bundle(kind: &str, name: &str) -> Option<PathBuf> {
    let dir = policies().join(name);
    if dir.join("manifest.toml").is_file() {
        return Some(dir);
    }
    let status = Command::new(python())
        .arg(root().join("policies/tools/export.py"))
        .args([kind, "--size", "paper", "--name", name, "--out"])
        .arg(&dir)
        .status();
    match status {
        Ok(s) if s.success() => Some(dir),
        _ => {
            println!(
                "{name}: could not export the paper-size bundle (needs policies/tools/setup.sh --export)"
            );
            None
        }
    }
}

fn synthetic_frame(camera: CameraId, w: u32, h: u32) -> CameraFrame {
    let pixels: Vec<u8> = (0..(w * h * 4) as usize)
        .map(|i| (i * 31 % 251) as u8)
        .collect();
    CameraFrame {
        camera,
        captured_at: Timestamp::from_nanos(0),
        sequence: 0,
        width_px: w,
        height_px: h,
        format: PixelFormat::Rgba8,
        pixels: Arc::from(pixels),
        intrinsics: None,
        endoscope_from_camera: None,
    }
}

/// One camera's frame of a rendered observation (`<task>_<camera>.png`, as `srt-console
/// render` writes them).
fn png_frame(dir: &Path, camera: CameraId) -> Result<CameraFrame, String> {
    let suffix = camera
        .feature_name()
        .trim_start_matches("observation.images.")
        .replace('.', "_");
    let path = std::fs::read_dir(dir)
        .map_err(|e| format!("{}: {e}", dir.display()))?
        .filter_map(Result::ok)
        .map(|e| e.path())
        .find(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.ends_with(&format!("_{suffix}.png")))
        })
        .ok_or_else(|| format!("{}: no *_{suffix}.png", dir.display()))?;
    let image = srt_core::png_file::read(&path).map_err(|e| e.to_string())?;
    Ok(CameraFrame {
        camera,
        captured_at: Timestamp::from_nanos(0),
        sequence: 0,
        width_px: image.width_px,
        height_px: image.height_px,
        format: image.format,
        pixels: Arc::from(image.pixels),
        intrinsics: None,
        endoscope_from_camera: None,
    })
}

/// The input tensor of one rendered observation, preprocessed as the console does.
fn observation(b: &PolicyBundle, dir: &Path) -> Result<Vec<f32>, String> {
    let frames = b
        .manifest()
        .cameras
        .iter()
        .map(|c| {
            CameraId::from_feature_name(&c.feature)
                .ok_or_else(|| format!("camera {} is not one of the four", c.feature))
                .and_then(|id| png_frame(dir, id))
        })
        .collect::<Result<Vec<_>, _>>()?;
    let mut pre = Preprocessor::new(&b.manifest().cameras);
    let mut tensor = vec![0.0; pre.len()];
    let refs: Vec<Option<&CameraFrame>> = frames.iter().map(Some).collect();
    pre.fill(&refs, &mut tensor).map_err(|e| e.to_string())?;
    Ok(tensor)
}

/// Largest difference, absolute and relative to the reference's RMS.
fn difference(out: &[f32], reference: &[f32]) -> (f64, f64) {
    let rms = (reference.iter().map(|v| f64::from(*v).powi(2)).sum::<f64>()
        / reference.len().max(1) as f64)
        .sqrt();
    let d = out
        .iter()
        .zip(reference)
        .map(|(a, b)| f64::from((a - b).abs()))
        .fold(0.0, f64::max);
    (d, d / rms)
}

/// Largest position (mm) and rotation (degrees) difference between two normalised chunks
/// once de-normalised with the bundle's statistics and decoded against the same anchor.
fn decoded_error(b: &PolicyBundle, out: &[f32], reference: &[f32]) -> Option<(f64, f64)> {
    let anchor = Bimanual::new(Pose::identity(), Pose::identity());
    let (mut x, mut y) = (Vec::new(), Vec::new());
    b.decode(out, &anchor, &mut x).ok()?;
    b.decode(reference, &anchor, &mut y).ok()?;
    let mut worst: (f64, f64) = (0.0, 0.0);
    for (p, q) in x.iter().zip(&y) {
        for arm in srt_core::frames::ArmId::ALL {
            let (a, c) = (p.get(arm).camera_from_tool, q.get(arm).camera_from_tool);
            let mm = (a.translation.vector - c.translation.vector).norm() * 1000.0;
            let deg = a.rotation.angle_to(&c.rotation).to_degrees();
            worst = (worst.0.max(mm), worst.1.max(deg));
        }
    }
    Some(worst)
}

/// Loads `dir` with `threads` intra-op threads on `provider` (or the bundle's own, where it
/// names one); the load time, s.
fn load(
    dir: &Path,
    threads: usize,
    provider: Provider,
) -> Result<(PolicyBundle, f64), srt_policy::BundleError> {
    let options = RuntimeOptions {
        intra_threads: threads,
        provider,
        // The bench measures every engine's deviation, the ones the console would refuse
        // on load included.
        check_parity: false,
        ..RuntimeOptions::default()
    };
    let t = Instant::now();
    let b = PolicyBundle::load(dir, &options)?;
    Ok((b, t.elapsed().as_secs_f64()))
}

/// The held-out observations `make_fast_bundle.sh` rendered.
fn heldout_dirs() -> Vec<PathBuf> {
    let mut dirs: Vec<PathBuf> = std::fs::read_dir(policies().join("heldout"))
        .map(|d| {
            d.filter_map(Result::ok)
                .map(|e| e.path())
                .filter(|p| p.is_dir())
                .collect()
        })
        .unwrap_or_default();
    dirs.sort();
    dirs
}

/// The child's part (`SRT_BENCH_CHILD=serve`, with the `onnxruntime-openvino` build in
/// `SRT_ORT_DYLIB`): loads ort fp32 on `OpenVINO` and the fastest path, reports their
/// accuracy, then serves `run <engine>` lines like `bench_peers.py`.
fn serve_openvino_engines(threads: usize) {
    let reference_dir = policies().join("act_paper");
    let mut engines: BTreeMap<&str, PolicyBundle> = BTreeMap::new();
    let mut report = serde_json::Map::new();
    let parity = read_f32_file(&reference_dir.join("parity/actions.f32")).ok();
    for (key, dir, provider) in [
        (
            "ort_openvino_fp32",
            reference_dir.clone(),
            Provider::OpenVinoFp32,
        ),
        // Its manifest names its engine (OpenVINO bf16).
        ("fastest", policies().join("act_paper_int8"), Provider::Cpu),
    ] {
        match load(&dir, threads, provider) {
            Ok((mut b, load_s)) => {
                let images = parity_input(b.image_len());
                let mut out = Vec::new();
                for _ in 0..2 {
                    b.infer_normalized_into(&images, &[], &mut out).unwrap();
                }
                let mut entry = json!({ "load_s": load_s, "provider": b.provider().id() });
                if let Some(r) = &parity {
                    let (abs, rel) = difference(&out, r);
                    entry["max_abs"] = json!(abs);
                    entry["rel_err"] = json!(rel);
                    if let Some((mm, deg)) = decoded_error(&b, &out, r) {
                        entry["mm"] = json!(mm);
                        entry["deg"] = json!(deg);
                    }
                }
                report.insert(key.to_owned(), entry);
                engines.insert(key, b);
            }
            Err(e) => {
                report.insert(key.to_owned(), json!({ "error": e.to_string() }));
            }
        }
    }
    // The fastest path on held-out simulator frames, against fp32 on the CPU provider.
    if let Some(fast) = engines.get_mut("fastest")
        && let Ok((mut reference, _)) = load(&reference_dir, threads, Provider::Cpu)
    {
        let (mut worst_mm, mut worst_deg, mut worst_rel, mut n) = (0.0f64, 0.0f64, 0.0f64, 0);
        let (mut a, mut b) = (Vec::new(), Vec::new());
        let mut failures = Vec::new();
        for dir in heldout_dirs() {
            match observation(&reference, &dir) {
                Ok(images) => {
                    reference
                        .infer_normalized_into(&images, &[], &mut a)
                        .unwrap();
                    fast.infer_normalized_into(&images, &[], &mut b).unwrap();
                    if let Some((mm, deg)) = decoded_error(fast, &b, &a) {
                        worst_mm = worst_mm.max(mm);
                        worst_deg = worst_deg.max(deg);
                        worst_rel = worst_rel.max(difference(&b, &a).1);
                        n += 1;
                    }
                }
                Err(e) => failures.push(e),
            }
        }
        report.insert(
            "heldout".into(),
            json!({ "observations": n, "mm": worst_mm, "deg": worst_deg, "rel_err": worst_rel, "failures": failures }),
        );
    }
    println!("{}", Value::Object(report));
    let images = parity_input(engines.values().next().map_or(0, PolicyBundle::image_len));
    let mut out = Vec::new();
    for line in std::io::stdin().lock().lines() {
        let Ok(line) = line else { break };
        let words: Vec<&str> = line.split_whitespace().collect();
        let reply = match words.as_slice() {
            ["run", key] => match engines.get_mut(*key) {
                Some(b) => {
                    let t = Instant::now();
                    b.infer_normalized_into(&images, &[], &mut out).unwrap();
                    json!({ "ms": t.elapsed().as_secs_f64() * 1000.0 })
                }
                None => json!({ "error": format!("no engine {key}") }),
            },
            _ => break,
        };
        println!("{reply}");
    }
}

/// An engine server: `bench_peers.py`, or this bench's child.
struct Server {
    child: Child,
    stdin: ChildStdin,
    stdout: BufReader<ChildStdout>,
}

impl Server {
    /// Starts `command`; its first line (the report).
    fn start(mut command: Command) -> Result<(Server, Value), String> {
        let mut child = command
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .spawn()
            .map_err(|e| e.to_string())?;
        let (Some(stdin), Some(stdout)) = (child.stdin.take(), child.stdout.take()) else {
            return Err("no pipes".into());
        };
        let mut server = Server {
            child,
            stdin,
            stdout: BufReader::new(stdout),
        };
        let report = server.reply().ok_or("it stopped before it was ready")?;
        Ok((server, report))
    }

    fn reply(&mut self) -> Option<Value> {
        let mut line = String::new();
        self.stdout.read_line(&mut line).ok()?;
        serde_json::from_str(&line).ok()
    }

    /// One query on `engine`, ms.
    fn run(&mut self, engine: &str) -> Option<f64> {
        writeln!(self.stdin, "run {engine}").ok()?;
        self.stdin.flush().ok()?;
        self.reply()?["ms"].as_f64()
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = writeln!(self.stdin, "quit");
        let _ = self.stdin.flush();
        let _ = self.child.wait();
    }
}

/// Where an engine runs.
#[derive(Clone, Copy, PartialEq)]
enum Host {
    Peers,
    Child,
    Local,
}

struct Engine {
    key: &'static str,
    label: &'static str,
    host: Host,
    times_ms: Vec<f64>,
    ratios: Vec<f64>,
    /// Its output's difference from PyTorch fp32 on the parity input.
    max_abs: Option<f64>,
    rel_err: Option<f64>,
    note: String,
}

fn act(threads: usize, rounds: usize) {
    let Some(dir) = bundle("act", "act_paper") else {
        return;
    };
    // Which processor: the ratios differ between machines (AMX or not, for instance).
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|m| m.trim().to_owned())
        })
        .unwrap_or_else(|| "unknown processor".into());
    println!(
        "ACT, paper size, one query, {threads} threads on {cpu}, {rounds} interleaved rounds (ratios: median over rounds of time / PyTorch fp32 time in the same round)"
    );
    let openvino = srt_policy::runtime::find_openvino_build()
        .filter(|_| wanted("fastest") || wanted("ort_openvino_fp32"));
    if openvino.is_some() && wanted("fastest") {
        let made = Command::new("bash")
            .arg(root().join("policies/tools/make_fast_bundle.sh"))
            .status()
            .is_ok_and(|s| s.success());
        if !made {
            println!(
                "  fastest path: could not make its bundle (policies/tools/make_fast_bundle.sh)"
            );
        }
    }

    let mut peers_cmd = Command::new(python());
    peers_cmd
        .arg(root().join("policies/tools/bench_peers.py"))
        .arg("--bundle")
        .arg(&dir)
        .args(["--threads", &threads.to_string()]);
    let mut peers = match Server::start(peers_cmd) {
        Ok(p) => Some(p),
        Err(e) => {
            println!(
                "  the Python peers did not start ({e}; needs policies/tools/setup.sh --export)"
            );
            None
        }
    };
    let child = openvino.clone().and_then(|library| {
        let mut cmd = Command::new(std::env::current_exe().ok()?);
        cmd.env("SRT_BENCH_CHILD", "serve")
            .env("SRT_ORT_DYLIB", &library)
            .env("SRT_BENCH_THREADS", threads.to_string());
        match Server::start(cmd) {
            Ok(c) => Some(c),
            Err(e) => {
                println!("  the OpenVINO engines did not start: {e}");
                None
            }
        }
    });
    if child.is_none() && (wanted("fastest") || wanted("ort_openvino_fp32")) {
        println!(
            "  no OpenVINO build of ONNX Runtime (policies/tools/setup.sh --openvino): its engines are left out"
        );
    }
    let (mut child, child_report) = match child {
        Some((c, r)) => (Some(c), r),
        None => (None, Value::Null),
    };
    let peers_report = peers.as_ref().map_or(Value::Null, |p| p.1.clone());
    let mut peers = peers.take().map(|p| p.0);

    let (mut local, load_s) = match load(&dir, threads, provider()) {
        Ok(loaded) => loaded,
        Err(e) => {
            println!("  ort: {e}");
            return;
        }
    };
    let images = parity_input(local.image_len());
    let parity = read_f32_file(&dir.join("parity/actions.f32")).ok();
    let mut out = Vec::new();
    for _ in 0..2 {
        local.infer_normalized_into(&images, &[], &mut out).unwrap();
    }
    let local_diff = parity.as_ref().map(|r| difference(&out, r));

    let mut engines: Vec<Engine> = Vec::new();
    // pytorch_fp32 always runs where it can: it is the baseline.
    let mut add = |key: &'static str, label, host, report: &Value| {
        if key != "pytorch_fp32" && !wanted(key) {
            return;
        }
        if let Some(e) = report["error"].as_str() {
            println!("  {label:<34} {e}");
            return;
        }
        engines.push(Engine {
            key,
            label,
            host,
            times_ms: Vec::new(),
            ratios: Vec::new(),
            max_abs: report["max_abs"].as_f64(),
            rel_err: report["rel_err"].as_f64(),
            note: String::new(),
        });
    };
    if peers.is_some() {
        for (key, label) in [
            ("pytorch_fp32", "PyTorch eager fp32 (baseline)"),
            ("pytorch_bf16", "PyTorch bf16 autocast"),
            ("openvino_bf16", "OpenVINO bf16 (Python)"),
        ] {
            add(key, label, Host::Peers, &peers_report["engines"][key]);
        }
    }
    // Labelled by the engine the bundle got, not the one asked for: a library without the
    // provider falls back to the CPU (and says so here), never under a GPU's name.
    if local.provider() != provider() {
        println!(
            "  ort: asked for {}, runs on {}: {}",
            provider().id(),
            local.provider().id(),
            local.engine().reason
        );
    }
    let local_label: &'static str = match local.provider() {
        Provider::Cpu => "ort fp32 from Rust, CPU EP",
        Provider::Cuda => "ort fp32 from Rust, CUDA EP",
        Provider::TensorRt => "ort fp32 from Rust, TensorRT EP",
        _ => "ort from Rust",
    };
    add(
        "ort_local",
        local_label,
        Host::Local,
        &json!({ "max_abs": local_diff.map(|d| d.0), "rel_err": local_diff.map(|d| d.1) }),
    );
    if child.is_some() {
        add(
            "ort_openvino_fp32",
            "ort fp32 from Rust, OpenVINO EP",
            Host::Child,
            &child_report["ort_openvino_fp32"],
        );
        add(
            "fastest",
            "fastest: int8 + bf16 (OpenVINO)",
            Host::Child,
            &child_report["fastest"],
        );
        for (key, want) in [
            ("ort_openvino_fp32", "openvino_fp32"),
            ("fastest", "openvino_bf16"),
        ] {
            let got = child_report[key]["provider"].as_str().unwrap_or("?");
            if got != want && child_report[key]["error"].is_null() {
                println!("  {key}: asked for {want}, ran on {got}: its row is {got}'s");
            }
        }
    }

    // The rounds.
    let gap = Duration::from_millis(50);
    for round in 0..rounds {
        let n = engines.len();
        let mut times = vec![None; n];
        for k in 0..n {
            let i = (k + round) % n;
            std::thread::sleep(gap);
            let e = &engines[i];
            times[i] = match e.host {
                Host::Peers => peers.as_mut().and_then(|p| p.run(e.key)),
                Host::Child => child.as_mut().and_then(|c| c.run(e.key)),
                Host::Local => {
                    let t = Instant::now();
                    local.infer_normalized_into(&images, &[], &mut out).unwrap();
                    Some(t.elapsed().as_secs_f64() * 1000.0)
                }
            };
        }
        let baseline = engines
            .iter()
            .position(|e| e.key == "pytorch_fp32")
            .and_then(|i| times[i]);
        for (e, t) in engines.iter_mut().zip(&times) {
            if let Some(t) = t {
                e.times_ms.push(*t);
                if let Some(b) = baseline {
                    e.ratios.push(t / b);
                }
            }
        }
    }
    drop(peers);
    for e in &mut engines {
        if e.times_ms.len() < rounds {
            e.note = format!("({} of {rounds} rounds ran)", e.times_ms.len());
        }
    }

    let ratio_of = |key: &str| {
        engines
            .iter()
            .find(|e| e.key == key && !e.ratios.is_empty())
            .map(|e| median(e.ratios.clone()))
    };
    for e in &engines {
        if e.times_ms.is_empty() {
            println!("  {:<34} did not run", e.label);
            continue;
        }
        let ms = median(e.times_ms.clone());
        let ratio = if e.ratios.is_empty() {
            "      -".to_owned()
        } else {
            let (lo, hi) = e
                .ratios
                .iter()
                .fold((f64::INFINITY, 0.0f64), |(lo, hi), r| {
                    (lo.min(*r), hi.max(*r))
                });
            format!("{:.2}× ({lo:.2}-{hi:.2})", median(e.ratios.clone()))
        };
        let err = match (e.rel_err, e.max_abs) {
            (Some(r), Some(a)) => format!("max diff {a:.1e} ({:.2} % of RMS)", r * 100.0),
            _ => "-".to_owned(),
        };
        println!(
            "  {:<34} {ms:>8.1} ms  {ratio:<19} {err} {}",
            e.label, e.note
        );
    }
    println!("  (ort CPU EP session load {load_s:.1} s)");

    // The goals.
    if matches!(local.provider(), Provider::Cuda | Provider::TensorRt)
        && let Some(e) = engines
            .iter()
            .find(|e| e.key == "ort_local" && !e.times_ms.is_empty())
    {
        let ms = median(e.times_ms.clone());
        println!(
            "  goal ACT on the {} provider <= 5 ms per query (on an H100): {} ({ms:.2} ms)",
            provider().id(),
            if ms <= 5.0 { "met" } else { "NOT met" }
        );
    }
    let fp32 = [ratio_of("ort_local"), ratio_of("ort_openvino_fp32")];
    let best_fp32 = fp32.iter().flatten().copied().fold(f64::INFINITY, f64::min);
    if best_fp32.is_finite() {
        println!(
            "  goal ort fp32 <= 0.70× PyTorch: {} (CPU EP {}, OpenVINO EP {})",
            if best_fp32 <= 0.70 { "met" } else { "NOT met" },
            fp32[0].map_or("-".into(), |r| format!("{r:.2}×")),
            fp32[1].map_or("-".into(), |r| format!("{r:.2}×")),
        );
    }
    if let Some(fast) = ratio_of("fastest") {
        let peers: Vec<(&str, f64)> = ["pytorch_fp32", "pytorch_bf16", "openvino_bf16"]
            .into_iter()
            .filter_map(|k| ratio_of(k).map(|r| (k, r)))
            .collect();
        let (best_name, peers_best) = peers
            .iter()
            .copied()
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .unwrap_or(("none", f64::INFINITY));
        let f = &child_report["fastest"];
        let h = &child_report["heldout"];
        println!(
            "  goal fastest <= 0.25× PyTorch and faster than every peer: {} ({fast:.2}×; best of the {} peers that ran: {best_name} {peers_best:.2}×)",
            if fast <= 0.25 && fast < peers_best && peers.len() == 3 {
                "met"
            } else if peers.len() < 3 {
                "not judged"
            } else {
                "NOT met"
            },
            peers.len()
        );
        println!(
            "  fastest path decoded vs fp32: parity input {:.3} mm, {:.3}° (vs PyTorch); {} held-out simulator observations: worst {:.3} mm, {:.3}° ({:.1} % of RMS) (vs ort fp32 CPU EP); goal 0.5 mm and 0.5°: {}",
            f["mm"].as_f64().unwrap_or(f64::NAN),
            f["deg"].as_f64().unwrap_or(f64::NAN),
            h["observations"].as_u64().unwrap_or(0),
            h["mm"].as_f64().unwrap_or(f64::NAN),
            h["deg"].as_f64().unwrap_or(f64::NAN),
            h["rel_err"].as_f64().unwrap_or(f64::NAN) * 100.0,
            {
                let worst = |k: &str| {
                    f[k].as_f64()
                        .unwrap_or(f64::NAN)
                        .max(h[k].as_f64().unwrap_or(f64::NAN))
                };
                if worst("mm") <= 0.5 && worst("deg") <= 0.5 && h["observations"].as_u64() > Some(0)
                {
                    "met"
                } else {
                    "NOT met"
                }
            }
        );
        if let Some(failures) = h["failures"].as_array()
            && !failures.is_empty()
        {
            println!("  held-out observations not read: {failures:?}");
        }
        println!(
            "  (OpenVINO session loads: fp32 {:.1} s, fastest {:.1} s)",
            child_report["ort_openvino_fp32"]["load_s"]
                .as_f64()
                .unwrap_or(f64::NAN),
            f["load_s"].as_f64().unwrap_or(f64::NAN)
        );
    }
    drop(child);

    // Preprocessing: the four native frames into the 4 × 3 × 224 × 224 tensor, interleaved.
    let frames = [
        synthetic_frame(CameraId::EndoscopeLeft, 1280, 1024),
        synthetic_frame(CameraId::EndoscopeRight, 1280, 1024),
        synthetic_frame(CameraId::WristPsm1, 640, 480),
        synthetic_frame(CameraId::WristPsm2, 640, 480),
    ];
    let refs: Vec<Option<&CameraFrame>> = frames.iter().map(Some).collect();
    let cameras = &local.manifest().cameras;
    let mut pres = [
        Preprocessor::new(cameras),
        Preprocessor::with_threads(cameras, threads),
    ];
    let mut tensor = vec![0.0; pres[0].len()];
    let mut times: [Vec<f64>; 2] = [Vec::new(), Vec::new()];
    for round in 0..(rounds * 2).max(20) + 2 {
        for (k, pre) in pres.iter_mut().enumerate() {
            let t = Instant::now();
            pre.fill(&refs, &mut tensor).unwrap();
            if round >= 2 {
                times[k].push(t.elapsed().as_secs_f64() * 1000.0);
            }
        }
    }
    let ratios: Vec<f64> = times[1].iter().zip(&times[0]).map(|(a, b)| a / b).collect();
    println!(
        "  {:<34} {:>8.1} ms on 1 thread, {:.1} ms on {threads} ({:.2}× of 1 thread)",
        "preprocessing, 4 native frames",
        median(times[0].clone()),
        median(times[1].clone()),
        median(ratios)
    );
    let anchor = Bimanual::new(Pose::identity(), Pose::identity());
    let mut targets = Vec::new();
    let ms = time_ms(200, 5, || {
        local.decode(&out, &anchor, &mut targets).unwrap();
    });
    println!("  {:<34} {:>8.3} ms", "decode a 100-step chunk", ms);
}

fn diffusion(threads: usize, iters: usize) {
    let Some(dir) = bundle("diffusion", "dp_paper") else {
        return;
    };
    let (mut b, _) = match load(&dir, threads, provider()) {
        Ok(loaded) => loaded,
        Err(e) => {
            println!("Diffusion Policy: {e}");
            return;
        }
    };
    println!("Diffusion Policy, paper size, one query, {threads} threads, ort fp32");
    let images = vec![0.1f32; b.image_len()];
    let chunk = b.manifest().action.chunk_size * 20;
    let noise: Vec<f32> = (0..chunk)
        .map(|i| ((i * 37 % 101) as f32 / 50.0) - 1.0)
        .collect();
    let mut out = Vec::new();
    for steps in [10, 100] {
        b.set_ddim_steps(steps);
        let n = if steps >= 100 { 3 } else { iters.min(10) };
        let ms = time_ms(n, 1, || {
            b.infer_normalized_into(&images, &noise, &mut out).unwrap();
        });
        println!(
            "  {:<34} {ms:>8.1} ms  (median of {n})",
            format!("{steps} DDIM steps")
        );
    }
}

fn main() {
    let threads = env_usize("SRT_BENCH_THREADS", 2);
    let rounds = env_usize("SRT_BENCH_ITERS", 15).max(1);
    if std::env::var("SRT_BENCH_CHILD").as_deref() == Ok("serve") {
        serve_openvino_engines(threads);
        return;
    }
    act(threads, rounds);
    diffusion(threads, rounds);
}

//! Finding and loading ONNX Runtime.
//!
//! ort's default build downloads ONNX Runtime from a host this kind of machine cannot reach,
//! so the console loads the shared library at run time (ort's `load-dynamic`) and finds it
//! on its own, in this order:
//!
//! 1. an explicit path: the config's `policy.onnxruntime` or [`RuntimeOptions::library`];
//! 2. the environment: `SRT_ORT_DYLIB`, then ort's own `ORT_DYLIB_PATH`;
//! 3. the project-local installs that `policies/tools/setup.sh` makes at the project root:
//!    the `onnxruntime` wheel in `.venv/`, and with `--openvino` the `onnxruntime-openvino`
//!    wheel (a build with the OpenVINO execution provider) in `.venv-openvino/`, which is
//!    looked in first when an OpenVINO provider is asked for;
//! 4. the system: `libonnxruntime.so` in `LD_LIBRARY_PATH`, `/usr/local/lib`, `/usr/lib`.
//!
//! The library is loaded once per process. Its minor version must be at least
//! [`MIN_MINOR_VERSION`] (ort's `api-24`, so that the 1.24 runtime of the
//! `onnxruntime-openvino` wheel loads too).

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use thiserror::Error;

/// The oldest ONNX Runtime minor version (1.x) this build can use.
pub const MIN_MINOR_VERSION: u32 = 24;

/// Environment variable naming the library file, checked first.
pub const ENV_LIBRARY: &str = "SRT_ORT_DYLIB";

/// ort's own environment variable for the library file.
pub const ENV_ORT_LIBRARY: &str = "ORT_DYLIB_PATH";

/// Environment variable naming the project root (where `.venv/` is looked for).
pub const ENV_PROJECT_DIR: &str = "SRT_PROJECT_DIR";

/// How to get ONNX Runtime, for error messages.
pub const HOW_TO_GET: &str = "run `policies/tools/setup.sh` (it installs the `onnxruntime` wheel \
from PyPI into .venv/ at the project root, where the console finds it), or `pip install \
onnxruntime` anywhere and set SRT_ORT_DYLIB to its \
site-packages/onnxruntime/capi/libonnxruntime.so.<version>";

/// Which execution provider runs the graphs.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, Default, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "snake_case")]
pub enum Provider {
    /// ONNX Runtime's CPU provider (the default, and the reference).
    #[default]
    Cpu,
    /// NVIDIA CUDA (needs the `onnxruntime-gpu` build).
    Cuda,
    /// NVIDIA `TensorRT` (needs the `onnxruntime-gpu` build and `TensorRT` itself).
    TensorRt,
    /// Intel `OpenVINO` on the CPU in fp32 (needs the `onnxruntime-openvino` build, 1.24).
    #[serde(rename = "openvino_fp32")]
    OpenVinoFp32,
    /// Intel `OpenVINO` on the CPU with bf16 inference (AVX-512 BF16 or AMX); not the
    /// reference: its chunks differ from fp32 by about 3 % of their RMS.
    #[serde(rename = "openvino_bf16")]
    OpenVinoBf16,
}

impl Provider {
    /// Stable name, as in configs.
    pub const fn id(self) -> &'static str {
        match self {
            Provider::Cpu => "cpu",
            Provider::Cuda => "cuda",
            Provider::TensorRt => "tensor_rt",
            Provider::OpenVinoFp32 => "openvino_fp32",
            Provider::OpenVinoBf16 => "openvino_bf16",
        }
    }

    /// The provider called `id` (as [`Provider::id`] writes it).
    pub fn from_id(id: &str) -> Option<Provider> {
        [
            Provider::Cpu,
            Provider::Cuda,
            Provider::TensorRt,
            Provider::OpenVinoFp32,
            Provider::OpenVinoBf16,
        ]
        .into_iter()
        .find(|p| p.id() == id)
    }
}

/// How sessions are made.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RuntimeOptions {
    /// An explicit library file (the config's path); searched first.
    pub library: Option<PathBuf>,
    /// The console's execution provider (`[policies] provider`): it chooses the process's
    /// library and is every bundle's engine unless the bundle prefers another that library
    /// has (see [`choose_engine`]).
    pub provider: Provider,
    /// Whether a bundle's own `[runtime] provider` (a bundle made for one engine, like an
    /// int8 one for `OpenVINO`) is honoured over `provider` where the library has it.
    pub bundle_provider: bool,
    /// Threads inside one operator (ONNX Runtime's intra-op pool).
    pub intra_threads: usize,
    /// Whether a bundle proves itself on load: its parity input run on its engine, checked
    /// against its stored outputs ([`crate::parity`]). On everywhere but in benchmarks that
    /// measure an engine the check would refuse.
    pub check_parity: bool,
}

impl Default for RuntimeOptions {
    fn default() -> Self {
        RuntimeOptions {
            library: None,
            provider: Provider::Cpu,
            bundle_provider: true,
            intra_threads: 2,
            check_parity: true,
        }
    }
}

/// Why ONNX Runtime is not available.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum RuntimeError {
    /// No library file was found.
    #[error("ONNX Runtime was not found (looked for {}); to get it, {HOW_TO_GET}", looked.join(", "))]
    NotFound {
        /// Where it was looked for.
        looked: Vec<String>,
    },
    /// A library file was found but did not load.
    #[error("ONNX Runtime at {} did not load: {message}; to get a working one, {HOW_TO_GET}", path.display())]
    Load {
        /// The file.
        path: PathBuf,
        /// ort's message (a version below 1.24 says so here).
        message: String,
    },
    /// A second, different library was asked for after one was loaded.
    #[error("ONNX Runtime is already loaded from {}; {} cannot be loaded as well", loaded.display(), asked.display())]
    AlreadyLoaded {
        /// The loaded one.
        loaded: PathBuf,
        /// The other one.
        asked: PathBuf,
    },
    /// The execution provider is not in this build of ONNX Runtime.
    #[error("execution provider {provider} is not available in the ONNX Runtime at {}: {message}", path.display())]
    Provider {
        /// The provider.
        provider: &'static str,
        /// The library.
        path: PathBuf,
        /// Why.
        message: String,
    },
}

/// The project root as built (policies/runtime's grandparent), for the `.venv` lookup.
fn built_project_dir() -> PathBuf {
    srt_core::assets::source_tree_dir()
}

/// The project-local environments, in the order they are searched for `provider`.
pub fn venvs_for(provider: Provider) -> Vec<String> {
    let (first, second) = match provider {
        Provider::OpenVinoFp32 | Provider::OpenVinoBf16 => (".venv-openvino", ".venv"),
        _ => (".venv", ".venv-openvino"),
    };
    vec![first.to_owned(), second.to_owned()]
}

/// `libonnxruntime.so.*` files in `dir/venv/lib/python*/site-packages/onnxruntime/capi/`.
fn venv_libraries(dir: &Path, venv: &str) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let Ok(entries) = std::fs::read_dir(dir.join(venv).join("lib")) else {
        return out;
    };
    for python in entries.flatten() {
        let capi = python
            .path()
            .join("site-packages")
            .join("onnxruntime")
            .join("capi");
        let Ok(files) = std::fs::read_dir(&capi) else {
            continue;
        };
        for f in files.flatten() {
            let name = f.file_name().to_string_lossy().into_owned();
            if name.starts_with("libonnxruntime.so") {
                out.push(f.path());
            }
        }
    }
    out.sort();
    out
}

/// Where [`find_library`] looks, after an explicit path.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct SearchPlaces {
    /// `SRT_ORT_DYLIB`, then `ORT_DYLIB_PATH`, as set.
    pub env: Vec<(&'static str, Option<PathBuf>)>,
    /// Directories whose environments may hold the wheel, first match wins.
    pub project_dirs: Vec<PathBuf>,
    /// The environments' names, in order (see [`venvs_for`]).
    pub venvs: Vec<String>,
    /// Directories that may hold `libonnxruntime.so`.
    pub system_dirs: Vec<PathBuf>,
}

impl SearchPlaces {
    /// This process's, for `provider`: its environment, the current directory and its
    /// ancestors, the source tree it was built from, the system's library directories.
    pub fn of_this_process(provider: Provider) -> SearchPlaces {
        let env = [ENV_LIBRARY, ENV_ORT_LIBRARY]
            .map(|v| (v, std::env::var_os(v).map(PathBuf::from)))
            .to_vec();
        let mut project_dirs = Vec::new();
        if let Some(v) = std::env::var_os(ENV_PROJECT_DIR) {
            project_dirs.push(PathBuf::from(v));
        }
        if let Ok(cwd) = std::env::current_dir() {
            project_dirs.extend(cwd.ancestors().map(Path::to_path_buf));
        }
        project_dirs.push(built_project_dir());
        let mut system_dirs: Vec<PathBuf> = std::env::var_os("LD_LIBRARY_PATH")
            .map(|v| std::env::split_paths(&v).collect())
            .unwrap_or_default();
        system_dirs
            .extend(["/usr/local/lib", "/usr/lib", "/usr/lib/x86_64-linux-gnu"].map(PathBuf::from));
        SearchPlaces {
            env,
            project_dirs,
            venvs: venvs_for(provider),
            system_dirs,
        }
    }
}

/// The OpenVINO build's library in the project's `.venv-openvino/`, if `setup.sh
/// --openvino` made one (for a process that must load that build and no other).
pub fn find_openvino_build() -> Option<PathBuf> {
    let places = SearchPlaces {
        env: Vec::new(),
        venvs: vec![".venv-openvino".to_owned()],
        system_dirs: Vec::new(),
        ..SearchPlaces::of_this_process(Provider::OpenVinoBf16)
    };
    find_library_in(None, &places).ok()
}

/// Finds the library for `provider` by the rules of the module docs; `explicit` is the
/// config's path.
pub fn find_library(explicit: Option<&Path>, provider: Provider) -> Result<PathBuf, RuntimeError> {
    find_library_in(explicit, &SearchPlaces::of_this_process(provider))
}

/// [`find_library`] over given places.
pub fn find_library_in(
    explicit: Option<&Path>,
    places: &SearchPlaces,
) -> Result<PathBuf, RuntimeError> {
    let mut looked = Vec::new();
    if let Some(p) = explicit {
        if p.is_file() {
            return Ok(p.to_path_buf());
        }
        looked.push(format!("the configured {} (no such file)", p.display()));
    }
    for (var, value) in &places.env {
        match value {
            Some(v) if v.is_file() => return Ok(v.clone()),
            Some(v) => looked.push(format!("{var}={} (no such file)", v.display())),
            None => looked.push(format!("{var} (unset)")),
        }
    }
    for venv in &places.venvs {
        for root in &places.project_dirs {
            if let Some(lib) = venv_libraries(root, venv).pop() {
                return Ok(lib);
            }
        }
    }
    looked.push(format!(
        "the project's {} (from the current directory up, and the source tree)",
        places.venvs.join(" and ")
    ));
    for dir in &places.system_dirs {
        let lib = dir.join("libonnxruntime.so");
        if lib.is_file() {
            return Ok(lib);
        }
    }
    looked.push("libonnxruntime.so in LD_LIBRARY_PATH, /usr/local/lib and /usr/lib".into());
    Err(RuntimeError::NotFound { looked })
}

/// The library loaded in this process, the provider it was chosen for, and ONNX Runtime's
/// environment (its thread pools and logging), kept for the process's lifetime.
type LoadedLibrary = (PathBuf, Provider, ort::environment::Environment);

static LOADED: OnceLock<Result<LoadedLibrary, RuntimeError>> = OnceLock::new();

/// ONNX Runtime, loaded.
#[derive(Debug, Clone, Copy)]
pub struct Loaded {
    /// The library file.
    pub library: &'static Path,
    /// The provider it was chosen for (the first one asked for in this process; a bundle
    /// loads it for the console's provider, see [`choose_engine`]).
    pub chosen_for: Provider,
    /// The process's environment, which sessions are made in.
    pub environment: &'static ort::environment::Environment,
}

/// Loads ONNX Runtime once per process (later calls return the first result), the library
/// found for the first `provider` asked for.
pub fn ensure_loaded(explicit: Option<&Path>, provider: Provider) -> Result<Loaded, RuntimeError> {
    let result = LOADED.get_or_init(|| {
        let path = find_library(explicit, provider)?;
        let load_error = |e: &dyn std::fmt::Display| RuntimeError::Load {
            path: path.clone(),
            message: e.to_string(),
        };
        let environment = ort::init_from(&path)
            .map_err(|e| load_error(&e))?
            .with_name("srt-console")
            .build()
            .map_err(|e| load_error(&e))?;
        Ok((path, provider, environment))
    });
    let (path, chosen_for, environment) = match result {
        Ok((p, c, e)) => (p.as_path(), *c, e),
        Err(e) => return Err(e.clone()),
    };
    if let Some(asked) = explicit
        && asked.is_file()
        && asked.canonicalize().ok() != path.canonicalize().ok()
    {
        return Err(RuntimeError::AlreadyLoaded {
            loaded: path.to_path_buf(),
            asked: asked.to_path_buf(),
        });
    }
    Ok(Loaded {
        library: path,
        chosen_for,
        environment,
    })
}

impl Provider {
    /// What the operator is told runs the graphs: the engine and its precision.
    pub const fn label(self) -> &'static str {
        match self {
            Provider::Cpu => "CPU (ONNX Runtime's CPU provider, fp32)",
            Provider::Cuda => "CUDA",
            Provider::TensorRt => "TensorRT",
            Provider::OpenVinoFp32 => "OpenVINO (fp32)",
            Provider::OpenVinoBf16 => "OpenVINO (bf16)",
        }
    }

    /// The provider's name as builds of ONNX Runtime are told apart (`OpenVINO`, `CUDA`).
    const fn family(self) -> &'static str {
        match self {
            Provider::Cpu => "CPU",
            Provider::Cuda => "CUDA",
            Provider::TensorRt => "TensorRT",
            Provider::OpenVinoFp32 | Provider::OpenVinoBf16 => "OpenVINO",
        }
    }
}

/// Whether the loaded library was built with `provider` (the CPU provider is in every
/// build). A build that has it may still fail to start it (CUDA without a GPU): that is an
/// error when the session is made. Asked before any library is loaded (which would make
/// `ort` panic), it says so.
pub fn provider_available(provider: Provider) -> Result<bool, String> {
    use ort::ep::ExecutionProvider as _;
    match LOADED.get() {
        Some(Ok(_)) => {}
        Some(Err(e)) => return Err(e.to_string()),
        None => {
            return Err(
                "ONNX Runtime's library is not loaded yet: load a bundle (or call ensure_loaded) first"
                    .to_owned(),
            );
        }
    }
    let available = match provider {
        Provider::Cpu => Ok(true),
        Provider::Cuda => ort::ep::CUDA::is_available(),
        Provider::TensorRt => ort::ep::TensorRT::is_available(),
        Provider::OpenVinoFp32 | Provider::OpenVinoBf16 => ort::ep::OpenVINO::is_available(),
    };
    available.map_err(|e| e.to_string())
}

/// The engine a bundle's graphs run on, and why that one.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Engine {
    /// The provider.
    pub provider: Provider,
    /// Why: whose choice it was, and what could not be had.
    pub reason: String,
}

impl Engine {
    /// `label: reason`, as the console's policy card shows it.
    pub fn describe(&self) -> String {
        format!("{}: {}", self.provider.label(), self.reason)
    }
}

/// Chooses the engine of a bundle whose `[runtime] provider` is `preferred`, by the one rule:
///
/// 1. the console's provider ([`RuntimeOptions::provider`], `[policies] provider`) chose the
///    process's library (once; see [`ensure_loaded`]) and is the engine of every bundle that
///    names none;
/// 2. a bundle's `[runtime] provider` (one made for an engine, like the int8 bundle for
///    OpenVINO bf16) is honoured over the console's when [`RuntimeOptions::bundle_provider`]
///    is on (the default) and the loaded library has it;
/// 3. what the loaded library lacks is replaced by the next in that order (the bundle's, the
///    console's, the CPU provider, which every build has), never refused: the reason says
///    what was asked for and why it is not used.
///
/// `available` says whether the loaded library has a provider ([`provider_available`]).
pub fn choose_engine(
    options: &RuntimeOptions,
    preferred: Option<Provider>,
    loaded: &Loaded,
    available: impl Fn(Provider) -> bool,
) -> Engine {
    let library = format!(
        "this process's ONNX Runtime ({}, chosen for the {} provider)",
        loaded.library.display(),
        loaded.chosen_for.id()
    );
    let lacks = |p: Provider| format!("{library} has no {} provider", p.family());
    let console = options.provider;
    let mut not_used: Vec<String> = Vec::new();
    match preferred {
        Some(p) if options.bundle_provider => {
            if available(p) {
                let over = if p == console {
                    String::new()
                } else {
                    format!(" (over the console's provider {})", console.id())
                };
                return with_bf16_note(Engine {
                    provider: p,
                    reason: format!("the bundle's [runtime] provider {}{over}", p.id()),
                });
            }
            not_used.push(format!("the bundle prefers {}, but {}", p.id(), lacks(p)));
        }
        Some(p) if p != console => not_used.push(format!(
            "the bundle prefers {}, but bundle preferences are off (bundle_provider = false)",
            p.id()
        )),
        _ => {}
    }
    let whose = format!("the console's provider {}", console.id());
    if available(console) {
        let reason = if not_used.is_empty() {
            whose
        } else {
            format!("{whose}: {}", not_used.join("; "))
        };
        return with_bf16_note(Engine {
            provider: console,
            reason,
        });
    }
    not_used.push(format!(
        "the console asks for {}, but {}",
        console.id(),
        lacks(console)
    ));
    Engine {
        provider: Provider::Cpu,
        reason: not_used.join("; "),
    }
}

/// Whether this CPU has bf16 instructions (`avx512_bf16` or `amx_bf16` in `/proc/cpuinfo`);
/// `None` where that cannot be read.
pub fn cpu_has_bf16() -> Option<bool> {
    let info = std::fs::read_to_string("/proc/cpuinfo").ok()?;
    let flags = info.lines().find(|l| l.starts_with("flags"))?;
    Some(
        flags
            .split_whitespace()
            .any(|f| f == "avx512_bf16" || f == "amx_bf16"),
    )
}

/// On OpenVINO bf16, says when the CPU has no bf16 instructions: the precision is only a
/// hint, and without them the plugin may compute in f32 (the parity check on load still
/// measures what it does).
fn with_bf16_note(mut engine: Engine) -> Engine {
    if engine.provider == Provider::OpenVinoBf16 && cpu_has_bf16() == Some(false) {
        engine.reason.push_str(
            "; bf16 is requested, but this CPU has no bf16 instructions (avx512_bf16, amx_bf16): OpenVINO may compute in f32",
        );
    }
    engine
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A temporary directory, removed when the test ends.
    fn temp_dir(name: &str) -> tempfile::TempDir {
        tempfile::Builder::new()
            .prefix(&format!("srt-policy-{name}-"))
            .tempdir()
            .unwrap_or_else(|e| panic!("temporary directory: {e}"))
    }

    #[test]
    fn absent_runtime_says_how_to_get_it() {
        let empty = temp_dir("empty");
        let places = SearchPlaces {
            env: vec![
                (
                    ENV_LIBRARY,
                    Some(PathBuf::from("/nonexistent/libonnxruntime.so")),
                ),
                (ENV_ORT_LIBRARY, None),
            ],
            project_dirs: vec![empty.path().to_path_buf()],
            venvs: venvs_for(Provider::Cpu),
            system_dirs: vec![PathBuf::from("/nonexistent")],
        };
        let e = find_library_in(Some(Path::new("/also/missing.so")), &places)
            .unwrap_err()
            .to_string();
        for part in [
            "ONNX Runtime was not found",
            "the configured /also/missing.so (no such file)",
            "SRT_ORT_DYLIB=/nonexistent/libonnxruntime.so (no such file)",
            "ORT_DYLIB_PATH (unset)",
            "policies/tools/setup.sh",
            "pip install onnxruntime",
        ] {
            assert!(e.contains(part), "{part:?} missing from: {e}");
        }
    }

    #[test]
    fn the_search_order_is_config_env_project_system() {
        let tmp = temp_dir("order");
        let root = tmp.path().to_path_buf();
        let capi = root.join(".venv/lib/python3.11/site-packages/onnxruntime/capi");
        std::fs::create_dir_all(&capi).unwrap_or_default();
        let venv_lib = capi.join("libonnxruntime.so.1.32.0");
        let env_lib = root.join("env.so");
        let config_lib = root.join("config.so");
        let system = root.join("sys");
        std::fs::create_dir_all(&system).unwrap_or_default();
        for f in [
            &venv_lib,
            &env_lib,
            &config_lib,
            &system.join("libonnxruntime.so"),
        ] {
            std::fs::write(f, b"").unwrap_or_default();
        }
        let ov_capi = root.join(".venv-openvino/lib/python3.11/site-packages/onnxruntime/capi");
        std::fs::create_dir_all(&ov_capi).unwrap_or_default();
        let ov_lib = ov_capi.join("libonnxruntime.so.1.24.1");
        std::fs::write(&ov_lib, b"").unwrap_or_default();
        let mut places = SearchPlaces {
            env: vec![(ENV_LIBRARY, Some(env_lib.clone()))],
            project_dirs: vec![root.clone()],
            venvs: venvs_for(Provider::Cpu),
            system_dirs: vec![system.clone()],
        };
        assert_eq!(
            find_library_in(Some(&config_lib), &places).ok(),
            Some(config_lib)
        );
        assert_eq!(find_library_in(None, &places).ok(), Some(env_lib));
        places.env.clear();
        assert_eq!(find_library_in(None, &places).ok(), Some(venv_lib));
        // An OpenVINO provider looks in the OpenVINO build's environment first.
        places.venvs = venvs_for(Provider::OpenVinoBf16);
        assert_eq!(find_library_in(None, &places).ok(), Some(ov_lib));
        places.project_dirs.clear();
        assert_eq!(
            find_library_in(None, &places).ok(),
            Some(system.join("libonnxruntime.so"))
        );
    }
}

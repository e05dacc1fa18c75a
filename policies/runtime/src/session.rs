//! One ONNX graph in an ONNX Runtime session, checked against what the manifest promised.

use std::path::{Path, PathBuf};

use ort::ep::ArbitrarilyConfigurableExecutionProvider;
use ort::session::Session;
use ort::session::builder::GraphOptimizationLevel;
use ort::value::{TensorElementType, ValueType};

use crate::error::BundleError;
use crate::manifest::{DType, GraphSpec, TensorSpec, shape_text};
use crate::runtime::{Provider, RuntimeError, RuntimeOptions, ensure_loaded};

/// A loaded graph whose inputs and outputs match its manifest table.
pub struct Graph {
    /// The ONNX Runtime session.
    pub(crate) session: Session,
    /// What the manifest says of it.
    pub spec: GraphSpec,
    /// The file.
    pub path: PathBuf,
}

impl std::fmt::Debug for Graph {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Graph")
            .field("path", &self.path)
            .field("spec", &self.spec)
            .finish_non_exhaustive()
    }
}

fn dtype_of(t: TensorElementType) -> Option<DType> {
    match t {
        TensorElementType::Float32 => Some(DType::Float32),
        TensorElementType::Int64 => Some(DType::Int64),
        _ => None,
    }
}

/// Checks one side (inputs or outputs) of the graph against the manifest's list.
fn check_side(
    path: &Path,
    side: &str,
    declared: &[TensorSpec],
    actual: &[(String, ValueType)],
) -> Result<(), BundleError> {
    let mut want: Vec<&str> = declared.iter().map(|t| t.name.as_str()).collect();
    let mut have: Vec<&str> = actual.iter().map(|(n, _)| n.as_str()).collect();
    want.sort_unstable();
    have.sort_unstable();
    if want != have {
        return Err(BundleError::field(
            path,
            format!("graph {side}"),
            format!("{} (as the manifest says)", want.join(", ")),
            have.join(", "),
        ));
    }
    for spec in declared {
        let Some((_, ty)) = actual.iter().find(|(n, _)| *n == spec.name) else {
            continue;
        };
        let ValueType::Tensor { ty, shape, .. } = ty else {
            return Err(BundleError::field(
                path,
                format!("graph {side} `{}`", spec.name),
                "a tensor",
                format!("{ty:?}"),
            ));
        };
        if dtype_of(*ty) != Some(spec.dtype) {
            return Err(BundleError::field(
                path,
                format!("graph {side} `{}` element type", spec.name),
                format!("{} (as the manifest says)", spec.dtype.id()),
                format!("{ty:?}"),
            ));
        }
        let dims: &[i64] = shape;
        // A dynamic dimension (-1) accepts the manifest's fixed size.
        let fits = dims.len() == spec.shape.len()
            && dims.iter().zip(&spec.shape).all(|(g, m)| *g < 0 || g == m);
        if !fits {
            return Err(BundleError::field(
                path,
                format!("graph {side} `{}` shape", spec.name),
                format!("{} (as the manifest says)", shape_text(&spec.shape)),
                shape_text(dims),
            ));
        }
    }
    Ok(())
}

impl Graph {
    /// Loads `dir/spec.file` and checks its inputs and outputs (names, element types,
    /// shapes) against `spec`.
    pub fn load(
        dir: &Path,
        spec: &GraphSpec,
        options: &RuntimeOptions,
    ) -> Result<Graph, BundleError> {
        let path = dir.join(&spec.file);
        if !path.is_file() {
            return Err(BundleError::Io {
                path,
                source: std::io::Error::new(std::io::ErrorKind::NotFound, "no such file"),
            });
        }
        let loaded = ensure_loaded(options.library.as_deref(), options.provider)?;
        let graph_error = |e: &dyn std::fmt::Display| BundleError::Graph {
            path: path.clone(),
            message: e.to_string(),
        };
        let mut builder = Session::builder(loaded.environment)
            .map_err(|e| graph_error(&e))?
            .with_optimization_level(GraphOptimizationLevel::Level3)
            .map_err(|e| graph_error(&e))?
            .with_intra_threads(options.intra_threads.max(1))
            .map_err(|e| graph_error(&e))?
            .with_inter_threads(1)
            .map_err(|e| graph_error(&e))?;
        let provider_error = |message: String| {
            BundleError::Runtime(RuntimeError::Provider {
                provider: options.provider.id(),
                path: loaded.library.to_path_buf(),
                message,
            })
        };
        builder = match options.provider {
            Provider::Cpu => builder,
            Provider::Cuda => builder
                .with_execution_providers([ort::ep::CUDA::default().build().error_on_failure()])
                .map_err(|e| provider_error(e.to_string()))?,
            Provider::TensorRt => builder
                .with_execution_providers([ort::ep::TensorRT::default().build().error_on_failure()])
                .map_err(|e| provider_error(e.to_string()))?,
            Provider::OpenVinoFp32 | Provider::OpenVinoBf16 => {
                let precision = if options.provider == Provider::OpenVinoBf16 {
                    "bf16"
                } else {
                    "f32"
                };
                // OpenVINO's own CPU settings, as JSON (the EP's `load_config`).
                let config = format!(
                    r#"{{"CPU":{{"INFERENCE_PRECISION_HINT":"{precision}","INFERENCE_NUM_THREADS":"{}","PERFORMANCE_HINT":"LATENCY"}}}}"#,
                    options.intra_threads.max(1)
                );
                let ep = ort::ep::OpenVINO::default()
                    .with_device_type("CPU")
                    .with_num_threads(options.intra_threads.max(1))
                    .with_arbitrary_config("load_config", config)
                    .build()
                    .error_on_failure();
                builder
                    .with_execution_providers([ep])
                    .map_err(|e| provider_error(e.to_string()))?
            }
        };
        let session = builder
            .commit_from_file(&path)
            .map_err(|e| graph_error(&e))?;
        let inputs: Vec<(String, ValueType)> = session
            .inputs()
            .iter()
            .map(|o| (o.name().to_owned(), o.dtype().clone()))
            .collect();
        let outputs: Vec<(String, ValueType)> = session
            .outputs()
            .iter()
            .map(|o| (o.name().to_owned(), o.dtype().clone()))
            .collect();
        check_side(&path, "inputs", &spec.inputs, &inputs)?;
        check_side(&path, "outputs", &spec.outputs, &outputs)?;
        Ok(Graph {
            session,
            spec: spec.clone(),
            path,
        })
    }

    /// Runs the graph on float32 inputs (`name`, data; shapes from the manifest) and writes
    /// the float32 output `output`, checked for its manifest shape, into `out` (cleared
    /// first; its allocation is reused, so a DDIM loop allocates nothing per step).
    pub fn run_f32_into(
        &mut self,
        inputs: &[(&str, &[f32])],
        int_inputs: &[(&str, &[i64])],
        output: &str,
        out: &mut Vec<f32>,
    ) -> Result<(), BundleError> {
        let path = self.path.clone();
        let err = |message: String| BundleError::Graph {
            path: path.clone(),
            message,
        };
        let mut values: Vec<(
            std::borrow::Cow<'_, str>,
            ort::session::SessionInputValue<'_>,
        )> = Vec::with_capacity(inputs.len() + int_inputs.len());
        for (name, data) in inputs {
            let shape = self.input_shape(name).map_err(&err)?;
            let tensor = ort::value::TensorRef::from_array_view((shape, *data))
                .map_err(|e| err(format!("input `{name}`: {e}")))?;
            values.push(((*name).into(), tensor.into()));
        }
        for (name, data) in int_inputs {
            let shape = self.input_shape(name).map_err(&err)?;
            let tensor = ort::value::TensorRef::from_array_view((shape, *data))
                .map_err(|e| err(format!("input `{name}`: {e}")))?;
            values.push(((*name).into(), tensor.into()));
        }
        let want: Vec<i64> = self
            .spec
            .output(output)
            .map(|t| t.shape.clone())
            .ok_or_else(|| err(format!("no output `{output}` in the manifest")))?;
        let outputs = self
            .session
            .run(values)
            .map_err(|e| err(format!("run: {e}")))?;
        let value = outputs
            .get(output)
            .ok_or_else(|| err(format!("the graph gave no output `{output}`")))?;
        let (shape, data) = value
            .try_extract_tensor::<f32>()
            .map_err(|e| err(format!("output `{output}`: {e}")))?;
        let dims: &[i64] = shape;
        if dims != want.as_slice() {
            return Err(err(format!(
                "output `{output}` has shape {}, the manifest says {}",
                shape_text(dims),
                shape_text(&want)
            )));
        }
        out.clear();
        out.extend_from_slice(data);
        Ok(())
    }

    fn input_shape(&self, name: &str) -> Result<Vec<i64>, String> {
        self.spec
            .input(name)
            .map(|t| t.shape.clone())
            .ok_or_else(|| format!("no input `{name}` in the manifest"))
    }
}

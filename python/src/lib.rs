//! `msdenoise._native`: the Rust side of the Python package, kept thin. It
//! turns numpy arrays and keyword arguments into the library's types
//! (values spelled as on the command line go through the CLI's own parsers,
//! so a bad value gets the CLI's message), calls the library with the GIL
//! released, and turns its results and errors back into Python's. The
//! package's API, its docstrings and the structured-array handling are the
//! Python in `msdenoise/__init__.py`.

use msdenoise::core::geom::Vec3;
use msdenoise::core::params::{parse_choice, VolumeThreshold};
use msdenoise::core::Cap;
use msdenoise::io::PointClass;
use msdenoise::job::{self, select::Returns, Job, Tiling};
use msdenoise::progress::Silent;
use numpy::{PyArray1, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::exceptions::{PyOSError, PyRuntimeError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyString};
use std::path::{Path, PathBuf};
use std::str::FromStr;

/// The library's error as the Python exception a caller expects: a file's
/// trouble as `OSError` naming the file (its errno subclass, such as
/// `FileNotFoundError`, when the system gave one), a bad argument as
/// `ValueError`. The message is the CLI's.
fn py_error(py: Python<'_>, e: msdenoise::Error) -> PyErr {
    use msdenoise::Error as E;
    let file_error = |path: &Path, err: PyErr| -> PyErr {
        // The file, as `filename` (a str, as Python's own OSErrors have it).
        let _ = err.value(py).setattr("filename", path.as_os_str());
        err
    };
    match &e {
        // OSError(errno, strerror, filename) picks the errno's subclass and
        // prints "[Errno 2] No such file or directory (os error 2): 'path'".
        E::Io { path, source } => match source.raw_os_error() {
            Some(n) => PyOSError::new_err((n, source.to_string(), path.as_os_str().to_owned())),
            None => file_error(path, PyOSError::new_err(e.to_string())),
        },
        E::Malformed { path, .. }
        | E::Unsupported { path, .. }
        | E::Las { path, .. }
        | E::Mismatch { path, .. } => file_error(path, PyOSError::new_err(e.to_string())),
        E::UnknownFormat { .. }
        | E::OverwritesInput { .. }
        | E::Incompatible(_)
        | E::InvalidParameter { .. } => PyValueError::new_err(e.to_string()),
        _ => PyRuntimeError::new_err(e.to_string()),
    }
}

/// A keyword's value as the command line would spell it: a str as it is, a
/// number as Python prints it (a float's repr reads back to the same
/// double; numpy's scalars through `__index__` or `__float__`). Anything
/// else, a bool included, is a `TypeError`.
fn spelled(name: &str, v: &Bound<'_, PyAny>) -> PyResult<String> {
    let wrong = || -> PyResult<String> {
        Err(PyTypeError::new_err(format!(
            "{name}: expected a number or a str, got {}",
            v.get_type().name()?
        )))
    };
    // Python's bool, and numpy's (named `bool` from numpy 2 on).
    let type_name = v.get_type().name()?;
    if v.is_instance_of::<PyBool>() || type_name == "bool" || type_name == "bool_" {
        return wrong();
    }
    if v.is_instance_of::<PyString>()
        || v.is_instance_of::<PyInt>()
        || v.is_instance_of::<PyFloat>()
    {
        return Ok(v.str()?.to_string());
    }
    for number in ["__index__", "__float__"] {
        if let Ok(n) = v.call_method0(number) {
            return Ok(n.str()?.to_string());
        }
    }
    wrong()
}

/// A value parsed by `parse` from its command-line spelling; a parse error
/// is a `ValueError` in clap's words.
fn parsed<T, E: std::fmt::Display>(
    name: &str,
    v: &Bound<'_, PyAny>,
    parse: impl Fn(&str) -> Result<T, E>,
) -> PyResult<T> {
    let s = spelled(name, v)?;
    parse(&s).map_err(|e| PyValueError::new_err(format!("invalid value '{s}' for '{name}': {e}")))
}

fn number<T: FromStr>(name: &str, v: &Bound<'_, PyAny>) -> PyResult<T>
where
    T::Err: std::fmt::Display,
{
    parsed(name, v, T::from_str)
}

fn flag(name: &str, v: &Bound<'_, PyAny>) -> PyResult<bool> {
    v.cast::<PyBool>()
        .map(|b| b.is_true())
        .map_err(|_| PyTypeError::new_err(format!("{name}: expected a bool")))
}

/// A list of ASPRS classes: a sequence of ints or the CLI's `2,6`.
fn class_list(name: &str, v: &Bound<'_, PyAny>) -> PyResult<Vec<u8>> {
    if let Ok(s) = v.cast::<PyString>() {
        return s
            .to_cow()?
            .split(',')
            .map(|c| parsed(name, &PyString::new(v.py(), c), u8::from_str))
            .collect();
    }
    let items: Vec<Bound<'_, PyAny>> = v.extract().map_err(|_| {
        PyTypeError::new_err(format!(
            "{name}: expected a sequence of ints or a str like \"2,6\""
        ))
    })?;
    items.iter().map(|c| number::<u8>(name, c)).collect()
}

/// Which call a keyword is checked for: every call takes the method's
/// parameters and the selection; only files take the out-of-core ones
/// (an array is denoised in memory), only arrays the noise flags.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Call {
    Array,
    File,
}

/// A call's job, its thread count, and (arrays) whether to return the
/// noise flags.
struct Request {
    job: Job,
    threads: Option<usize>,
    write_noise: bool,
}

/// The job for these keyword arguments (names and defaults the CLI's, with
/// `_` for `-`), as `flags.rs` makes it from the flags.
fn request(
    function: &str,
    call: Call,
    input: PathBuf,
    output: PathBuf,
    params: Option<&Bound<'_, PyDict>>,
) -> PyResult<Request> {
    let mut job = Job::new(input, output);
    let (mut threads, mut write_noise) = (None, false);
    let (mut classify_noise, mut classify_only) = (None, false);
    let (mut tile_points, mut out_of_core) = (None, false);
    let Some(params) = params else {
        return Ok(Request {
            job,
            threads,
            write_noise,
        });
    };
    for (key, v) in params.iter() {
        let key: String = key.extract()?;
        let name = key.as_str();
        let none = v.is_none();
        let p = &mut job.params;
        match (name, call) {
            ("method", _) => p.method = parsed(name, &v, parse_choice)?,
            ("kernel", _) => p.kernel = parsed(name, &v, parse_choice)?,
            ("clustering", _) => p.clustering = parsed(name, &v, parse_choice)?,
            ("k", _) => p.k = if none { None } else { Some(number(name, &v)?) },
            ("iterations", _) => p.iterations = if none { None } else { Some(number(name, &v)?) },
            ("h_normal", _) => p.h_normal = if none { None } else { Some(number(name, &v)?) },
            ("h_curvature", _) => p.h_curvature = if none { None } else { Some(number(name, &v)?) },
            ("mode_radius", _) => p.mode_radius = number(name, &v)?,
            ("sigma_spatial", _) => p.sigma_spatial = number(name, &v)?,
            ("sigma_offset", _) => p.sigma_offset = number(name, &v)?,
            ("sigma_curvature", _) => p.sigma_curvature = number(name, &v)?,
            ("max_shift_steps", _) => p.max_shift_steps = number(name, &v)?,
            ("shift_epsilon", _) => p.shift_epsilon = number(name, &v)?,
            ("max_displacement", _) => {
                p.max_displacement = if none { Cap::None } else { number(name, &v)? }
            }
            ("volume_threshold", _) => {
                p.volume_threshold = if none {
                    None
                } else {
                    number::<VolumeThreshold>(name, &v)?.0
                }
            }
            ("classes", _) => {
                job.select.classes = (!none).then(|| class_list(name, &v)).transpose()?
            }
            ("ignore_classes", _) => {
                job.select.ignore_classes = if none {
                    Vec::new()
                } else {
                    class_list(name, &v)?
                }
            }
            ("returns", _) => {
                job.select.last_returns =
                    parsed::<Returns, _>(name, &v, parse_choice)? == Returns::Last
            }
            ("classify_noise", _) => {
                classify_noise = if none {
                    None
                } else if v.is_instance_of::<PyBool>() {
                    // The bare flag: its default class.
                    flag(name, &v)?.then_some(job::DEFAULT_NOISE_CLASS)
                } else {
                    Some(number(name, &v)?)
                }
            }
            ("classify_only", _) => classify_only = flag(name, &v)?,
            ("write_segment", _) => job.fields.segment = flag(name, &v)?,
            ("write_normal", _) => job.fields.normal = flag(name, &v)?,
            ("write_displacement", _) => job.fields.displacement = flag(name, &v)?,
            ("threads", _) => threads = if none { None } else { Some(number(name, &v)?) },
            ("write_noise", Call::Array) => write_noise = flag(name, &v)?,
            ("memory", Call::File) => job.memory = parsed(name, &v, job::parse_size)?,
            ("tmp_dir", Call::File) => job.tmp_dir = if none { None } else { Some(v.extract()?) },
            ("page_cache", Call::File) => {
                job.page_cache = if none {
                    None
                } else {
                    Some(parsed(name, &v, job::parse_size)?)
                }
            }
            ("tile_points", Call::File) => {
                tile_points = if none { None } else { Some(number(name, &v)?) }
            }
            ("out_of_core", Call::File) => out_of_core = flag(name, &v)?,
            ("temp_space", Call::File) => job.temp_space = parsed(name, &v, parse_choice)?,
            _ => {
                return Err(PyTypeError::new_err(format!(
                    "{function}() got an unexpected keyword argument '{name}'"
                )))
            }
        }
    }
    job.noise_class = job::noise_class(classify_noise, classify_only);
    job.classify_only = classify_only;
    job.tiling = Tiling::of(tile_points, out_of_core);
    Ok(Request {
        job,
        threads,
        write_noise,
    })
}

/// Runs `f` on `threads` worker threads (all cores: `None`).
fn with_threads<T: Send>(
    threads: Option<usize>,
    f: impl FnOnce() -> msdenoise::Result<T> + Send,
) -> Result<msdenoise::Result<T>, String> {
    match threads {
        None => Ok(f()),
        Some(n) => rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build()
            .map(|pool| pool.install(f))
            .map_err(|e| format!("could not start the thread pool: {e}")),
    }
}

/// Runs the library call `f` with the GIL released, on the asked threads.
fn run<T: Send>(
    py: Python<'_>,
    threads: Option<usize>,
    f: impl FnOnce() -> msdenoise::Result<T> + Send,
) -> PyResult<T> {
    py.detach(|| with_threads(threads, f))
        .map_err(PyRuntimeError::new_err)?
        .map_err(|e| py_error(py, e))
}

/// The name that stands for the caller's arrays in the report and in
/// messages.
const ARRAY: &str = "<array>";

/// Denoises `xyz` ((n, 3) float64, C order), with the LiDAR fields of a
/// structured array when it had them (each n bytes); returns a dict of the
/// outputs (`positions`, `report` as JSON, and those asked for).
#[pyfunction]
#[pyo3(signature = (xyz, classification=None, return_number=None, number_of_returns=None, withheld=None, params=None))]
fn denoise<'py>(
    py: Python<'py>,
    xyz: PyReadonlyArray2<'py, f64>,
    classification: Option<PyReadonlyArray1<'py, u8>>,
    return_number: Option<PyReadonlyArray1<'py, u8>>,
    number_of_returns: Option<PyReadonlyArray1<'py, u8>>,
    withheld: Option<PyReadonlyArray1<'py, u8>>,
    params: Option<Bound<'py, PyDict>>,
) -> PyResult<Bound<'py, PyDict>> {
    let req = request(
        "denoise",
        Call::Array,
        ARRAY.into(),
        ARRAY.into(),
        params.as_ref(),
    )?;
    if xyz.shape()[1] != 3 {
        return Err(PyValueError::new_err(format!(
            "xyz: expected an (n, 3) array, got shape {:?}",
            xyz.shape()
        )));
    }
    let flat = xyz
        .as_slice()
        .map_err(|_| PyValueError::new_err("xyz: expected a C-contiguous array"))?;
    let (positions, _) = flat.as_chunks::<3>();
    let n = positions.len();
    let field = |name: &str, a: &Option<PyReadonlyArray1<'py, u8>>| -> PyResult<Option<Vec<u8>>> {
        let Some(a) = a else { return Ok(None) };
        let s = a
            .as_slice()
            .map_err(|_| PyValueError::new_err(format!("{name}: expected a contiguous array")))?;
        if s.len() != n {
            return Err(PyValueError::new_err(format!(
                "{name}: {} values for {n} points",
                s.len()
            )));
        }
        Ok(Some(s.to_vec()))
    };
    let fields = [
        field("Classification", &classification)?,
        field("ReturnNumber", &return_number)?,
        field("NumberOfReturns", &number_of_returns)?,
        field("Withheld", &withheld)?,
    ];
    // The fields a structured array lacks read as a LiDAR point without
    // them does: class 0, the single return of its pulse, not withheld.
    let classes: Option<Vec<PointClass>> = fields.iter().any(Option::is_some).then(|| {
        let at = |f: &Option<Vec<u8>>, i: usize, default: u8| f.as_ref().map_or(default, |v| v[i]);
        (0..n)
            .map(|i| PointClass {
                class: at(&fields[0], i, 0),
                return_number: at(&fields[1], i, 1),
                number_of_returns: at(&fields[2], i, 1),
                withheld: at(&fields[3], i, 0) != 0,
            })
            .collect()
    });
    let job = &req.job;
    let out = run(py, req.threads, || {
        job::points::denoise_points(positions, classes.as_deref(), job, &Silent)
    })?;
    let result = PyDict::new(py);
    result.set_item("positions", vec3s(py, &out.positions)?)?;
    result.set_item(
        "report",
        serde_json::to_string(&out.report).map_err(to_runtime)?,
    )?;
    if req.write_noise {
        result.set_item("noise", PyArray1::from_vec(py, out.noise_flags()))?;
    }
    if job.fields.normal {
        result.set_item("normal", vec3s(py, &out.normals)?)?;
    }
    if let Some(labels) = out.labels {
        result.set_item("segment", PyArray1::from_vec(py, labels))?;
    }
    if let Some(d) = out.displacement {
        result.set_item("displacement", PyArray1::from_vec(py, d))?;
    }
    if let Some(c) = out.classification {
        result.set_item("classification", PyArray1::from_vec(py, c))?;
    }
    Ok(result)
}

/// An (n, 3) float64 array of points.
fn vec3s<'py>(py: Python<'py>, v: &[Vec3]) -> PyResult<Bound<'py, PyAny>> {
    let flat: Vec<f64> = v.iter().flatten().copied().collect();
    Ok(PyArray1::from_vec(py, flat)
        .reshape([v.len(), 3])?
        .into_any())
}

fn to_runtime(e: impl std::fmt::Display) -> PyErr {
    PyRuntimeError::new_err(e.to_string())
}

/// Denoises the file `src` into `dst` (`job::run`); returns the report as
/// JSON.
#[pyfunction]
#[pyo3(signature = (src, dst, params=None))]
fn denoise_file(
    py: Python<'_>,
    src: PathBuf,
    dst: PathBuf,
    params: Option<Bound<'_, PyDict>>,
) -> PyResult<String> {
    let req = request("denoise_file", Call::File, src, dst, params.as_ref())?;
    let job = &req.job;
    let report = run(py, req.threads, || job::run(job, &Silent))?;
    serde_json::to_string(&report).map_err(to_runtime)
}

/// The catalog's jobs for `paths` (directories: their point files, by
/// name) into `out_dir`, as the CLI's `--out-dir` names the outputs; the
/// directory is created.
fn catalog_jobs(
    py: Python<'_>,
    function: &str,
    paths: &[PathBuf],
    out_dir: &Path,
    suffix: &str,
    params: Option<&Bound<'_, PyDict>>,
) -> PyResult<(Option<usize>, Vec<Job>)> {
    let req = request(function, Call::File, PathBuf::new(), PathBuf::new(), params)?;
    let inputs = job::inputs::expand(paths).map_err(|e| py_error(py, e))?;
    let jobs = inputs
        .iter()
        .map(|i| Job {
            input: i.clone(),
            output: job::inputs::in_dir(i, out_dir, suffix),
            ..req.job.clone()
        })
        .collect();
    std::fs::create_dir_all(out_dir).map_err(|e| py_error(py, msdenoise::Error::io(out_dir, e)))?;
    Ok((req.threads, jobs))
}

/// A catalog run's `{"files": reports, "failed": failures}` as JSON, the
/// CLI's `--report`.
fn catalog_report(catalog: &job::catalog::Catalog, skipped: &[PathBuf]) -> PyResult<String> {
    serde_json::to_string(&serde_json::json!({
        "files": catalog.reports,
        "failed": catalog.failed,
        "skipped": skipped,
    }))
    .map_err(to_runtime)
}

/// Denoises the catalog `paths` as one scan into `out_dir`
/// (`job::catalog::run`), as the CLI's `--out-dir` does (`resume`:
/// `--resume`); returns the report as JSON.
#[pyfunction]
#[pyo3(signature = (paths, out_dir, suffix=String::new(), keep_going=false, resume=false, params=None))]
#[allow(clippy::too_many_arguments)]
fn denoise_catalog(
    py: Python<'_>,
    paths: Vec<PathBuf>,
    out_dir: PathBuf,
    suffix: String,
    keep_going: bool,
    resume: bool,
    params: Option<Bound<'_, PyDict>>,
) -> PyResult<String> {
    let (threads, jobs) = catalog_jobs(
        py,
        "denoise_catalog",
        &paths,
        &out_dir,
        &suffix,
        params.as_ref(),
    )?;
    let options = job::catalog::CatalogOptions {
        resume,
        keep_going,
        ..Default::default()
    };
    let done = run(py, threads, || job::catalog::run(&jobs, &options, &Silent))?;
    catalog_report(&done.catalog, &done.skipped)
}

/// The plan of the catalog `paths` (`job::catalog::plan_catalog`: its
/// noise estimate, bandwidths and file bounds), as JSON, for the parts
/// that [`catalog_part`] runs.
#[pyfunction]
#[pyo3(signature = (paths, out_dir, suffix=String::new(), params=None))]
fn plan_catalog(
    py: Python<'_>,
    paths: Vec<PathBuf>,
    out_dir: PathBuf,
    suffix: String,
    params: Option<Bound<'_, PyDict>>,
) -> PyResult<String> {
    let (threads, jobs) = catalog_jobs(
        py,
        "denoise_catalog",
        &paths,
        &out_dir,
        &suffix,
        params.as_ref(),
    )?;
    let plan = run(py, threads, || job::catalog::plan_catalog(&jobs, &Silent))?;
    serde_json::to_string(&plan).map_err(to_runtime)
}

/// Denoises the files `files` (indices) of the catalog `paths` with its
/// plan (`job::catalog::run` with the plan and those files, skipping the
/// complete ones with `resume`): the bytes the whole catalog's run writes
/// for them. Returns the report as JSON.
#[pyfunction]
#[pyo3(signature = (paths, out_dir, plan, files, suffix=String::new(), keep_going=false, resume=false, params=None))]
#[allow(clippy::too_many_arguments)]
fn catalog_part(
    py: Python<'_>,
    paths: Vec<PathBuf>,
    out_dir: PathBuf,
    plan: &str,
    files: Vec<usize>,
    suffix: String,
    keep_going: bool,
    resume: bool,
    params: Option<Bound<'_, PyDict>>,
) -> PyResult<String> {
    let plan: job::catalog::CatalogPlan =
        serde_json::from_str(plan).map_err(|e| PyValueError::new_err(format!("plan: {e}")))?;
    let (threads, jobs) = catalog_jobs(
        py,
        "denoise_catalog",
        &paths,
        &out_dir,
        &suffix,
        params.as_ref(),
    )?;
    let options = job::catalog::CatalogOptions {
        plan: Some(plan),
        files: Some(files),
        resume,
        keep_going,
        ..Default::default()
    };
    let done = run(py, threads, || job::catalog::run(&jobs, &options, &Silent))?;
    catalog_report(&done.catalog, &done.skipped)
}

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(denoise, m)?)?;
    m.add_function(wrap_pyfunction!(denoise_file, m)?)?;
    m.add_function(wrap_pyfunction!(denoise_catalog, m)?)?;
    m.add_function(wrap_pyfunction!(plan_catalog, m)?)?;
    m.add_function(wrap_pyfunction!(catalog_part, m)?)?;
    Ok(())
}

//! `imps fmu`: a case packaged as an FMI Co-Simulation FMU, a zip archive (FMI 3.0 and
//! 2.0, "FMU distribution") of
//! - `modelDescription.xml` ([`super::model_description`]);
//! - `binaries/x86_64-linux/MODEL.so` (FMI 2.0: `binaries/linux64/`): the shared library
//!   built from `fmu/` (the library core and the FMI front end only), renamed to the model
//!   identifier;
//! - `resources/case.toml`: the case text after `--set`, which the library runs;
//! - `documentation/index.html`.

use super::model_description::{documentation, model_description, Description, FmiVersion};
use super::variables::Variables;
use crate::scene::Scene;
use std::io::Write;
use std::path::{Path, PathBuf};

/// The file name cargo gives the FMU library (`cargo build --release -p imps-fmu`).
pub const LIBRARY_FILE: &str = "libimps_fmu.so";

#[derive(Debug, thiserror::Error)]
pub enum PackageError {
    #[error("{0}")]
    Scene(#[from] crate::scene::SceneError),
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{0}")]
    Zip(#[from] zip::result::ZipError),
    #[error(
        "the FMU library {LIBRARY_FILE} was not found (looked in: {looked}); build it with \
         `cargo build --release -p imps-fmu`, or name it with --library or IMPS_FMU_LIBRARY"
    )]
    NoLibrary { looked: String },
}

/// The library to package: `given`, else `$IMPS_FMU_LIBRARY`, else [`LIBRARY_FILE`] next
/// to the running executable.
pub fn find_library(given: Option<&Path>) -> Result<PathBuf, PackageError> {
    if let Some(p) = given {
        return Ok(p.to_path_buf());
    }
    let mut looked = Vec::new();
    if let Some(p) = std::env::var_os("IMPS_FMU_LIBRARY") {
        return Ok(PathBuf::from(p));
    }
    if let Ok(exe) = std::env::current_exe() {
        if let Some(dir) = exe.parent() {
            let p = dir.join(LIBRARY_FILE);
            if p.is_file() {
                return Ok(p);
            }
            looked.push(p.display().to_string());
        }
    }
    Err(PackageError::NoLibrary {
        looked: looked.join(", "),
    })
}

/// The binaries' folder of this platform: FMI 3.0 names it by architecture and OS, FMI 2.0
/// by OS and word size.
pub fn platform(version: FmiVersion) -> &'static str {
    match version {
        FmiVersion::V3 => "x86_64-linux",
        FmiVersion::V2 => "linux64",
    }
}

/// The model identifier of a case name: a C identifier (letters, digits, `_`).
pub fn model_identifier(name: &str) -> String {
    let mut id: String = name
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
        .collect();
    if !id.starts_with(|c: char| c.is_ascii_alphabetic() || c == '_') {
        id.insert(0, '_');
    }
    id
}

/// What [`package`] wrote.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Packaged {
    pub path: PathBuf,
    pub model_identifier: String,
    pub fmi_version: String,
    pub variables: usize,
    pub library_bytes: u64,
    pub fmu_bytes: u64,
}

/// Package `scene` as an FMU of `version` at `out`, with the shared library `library`.
pub fn package(
    scene: &Scene,
    version: FmiVersion,
    library: &Path,
    out: &Path,
) -> Result<Packaged, PackageError> {
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| PackageError::Io { path, source }
    };
    let vars = Variables::of(scene)?;
    let id = model_identifier(&scene.name);
    let steps = scene.case.numerics.steps as f64;
    let d = Description {
        model_name: &scene.name,
        model_identifier: &id,
        case_text: &scene.text,
        stop_time: steps * vars.dt,
    };
    let lib = std::fs::read(library).map_err(io(library))?;
    let tmp = out.with_extension("fmu.partial");
    let file = std::fs::File::create(&tmp).map_err(io(&tmp))?;
    let mut zip = zip::ZipWriter::new(file);
    let opts = zip::write::SimpleFileOptions::default()
        .compression_method(zip::CompressionMethod::Deflated);
    let bin_opts = opts.unix_permissions(0o755);
    let description = model_description(&d, &vars, version);
    let docs = documentation(&d, &vars, version);
    let entries: [(String, &[u8], _); 4] = [
        ("modelDescription.xml".into(), description.as_bytes(), opts),
        (
            format!("binaries/{}/{id}.so", platform(version)),
            &lib,
            bin_opts,
        ),
        ("resources/case.toml".into(), scene.text.as_bytes(), opts),
        ("documentation/index.html".into(), docs.as_bytes(), opts),
    ];
    for (name, bytes, o) in entries {
        zip.start_file(name, o)?;
        zip.write_all(bytes).map_err(io(&tmp))?;
    }
    zip.finish()?;
    std::fs::rename(&tmp, out).map_err(io(out))?;
    let fmu_bytes = std::fs::metadata(out).map_err(io(out))?.len();
    Ok(Packaged {
        path: out.to_path_buf(),
        model_identifier: id,
        fmi_version: if version == FmiVersion::V3 {
            "3.0"
        } else {
            "2.0"
        }
        .into(),
        variables: vars.list.len(),
        library_bytes: lib.len() as u64,
        fmu_bytes,
    })
}

//! Camera files as users have them, told apart by content: vservo's JSON (the fields of
//! [`Intrinsics`], `distortion_coefficients` optional); OpenCV FileStorage YAML, XML or
//! JSON with `camera_matrix`, `distortion_coefficients`, `image_width`, `image_height` (as
//! OpenCV's calibration sample and `cv::FileStorage` write them); ROS `camera_info` YAML
//! (`camera_matrix`, `distortion_model` plumb_bob or rational_polynomial,
//! `distortion_coefficients`, `image_width`, `image_height`). Read through OpenCV's
//! FileStorage (the only user of it).

use std::path::{Path, PathBuf};

use opencv::core::{FileNode, FileStorage};
use opencv::prelude::*;

use crate::core::camera::Intrinsics;
use crate::core::distortion::Distortion;

/// Which kind of file a camera came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CameraFormat {
    VservoJson,
    OpenCv,
    RosCameraInfo,
}

/// A camera file that cannot be read or is not a camera: one line naming the file and the key at fault.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum CameraFileError {
    /// The file cannot be read (missing, a directory, not UTF-8…).
    #[error("camera file {}: {why}", path.display())]
    Unreadable { path: PathBuf, why: String },
    /// What the file's text holds is wrong (the error inside).
    #[error("camera file {}: {error}", path.display())]
    InFile { path: PathBuf, error: Box<CameraFileError> },
    /// None of the formats: not vservo JSON, not a FileStorage (OpenCV's message, when it gave one).
    #[error("not a camera file vservo knows (vservo JSON, OpenCV YAML/XML/JSON, ROS camera_info){detail}", detail = .0.as_ref().map(|m| format!(": {m}")).unwrap_or_default())]
    UnknownFormat(Option<String>),
    /// vservo's JSON camera with a field missing or out of range.
    #[error("{0}")]
    VservoJson(String),
    /// A key the format needs is not there.
    #[error("no key \"{0}\"")]
    MissingKey(String),
    /// A key is there but its value is not what it must be.
    #[error("key \"{key}\": {why}")]
    BadKey { key: String, why: String },
    /// OpenCV's FileStorage failed reading a node.
    #[error("{0}")]
    Storage(String),
    /// The file cannot be written.
    #[error("{}: {why}", path.display())]
    Write { path: PathBuf, why: String },
}

fn bad_key(key: &str, why: impl std::fmt::Display) -> CameraFileError {
    CameraFileError::BadKey { key: key.to_string(), why: why.to_string() }
}

/// Reads a camera file; errors are one line naming the file and, when one is at fault, the key.
pub fn read(path: &Path) -> Result<(Intrinsics, CameraFormat), CameraFileError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| CameraFileError::Unreadable { path: path.to_path_buf(), why: e.to_string() })?;
    parse(&text).map_err(|e| CameraFileError::InFile { path: path.to_path_buf(), error: Box::new(e) })
}

/// Parses a camera file's text (any of the formats).
pub fn parse(text: &str) -> Result<(Intrinsics, CameraFormat), CameraFileError> {
    let t = text.trim_start();
    if t.starts_with('{') {
        if let Ok(v) = serde_json::from_str::<serde_json::Value>(t) {
            if v.get("fu_px").is_some() {
                let cam: Intrinsics =
                    serde_json::from_value(v).map_err(|e| CameraFileError::VservoJson(e.to_string()))?;
                cam.validate().map_err(|e| CameraFileError::VservoJson(e.to_string()))?;
                return Ok((cam, CameraFormat::VservoJson));
            }
        }
    }
    // FileStorage needs its YAML directive; ROS files have none.
    let source = if t.starts_with('%') || t.starts_with('<') || t.starts_with('{') {
        text.to_string()
    } else {
        format!("%YAML:1.0\n---\n{text}")
    };
    let fs = FileStorage::new(&source, opencv::core::FileStorage_READ | opencv::core::FileStorage_MEMORY, "")
        .map_err(|e| CameraFileError::UnknownFormat(Some(one_line(&e.message))))?;
    if !fs.is_opened().unwrap_or(false) {
        return Err(CameraFileError::UnknownFormat(None));
    }
    let node = |key: &str| -> Result<FileNode, CameraFileError> {
        let n = fs.get(key).map_err(|e| CameraFileError::Storage(one_line(&e.message)))?;
        if n.is_none().unwrap_or(true) {
            return Err(CameraFileError::MissingKey(key.to_string()));
        }
        Ok(n)
    };
    let model = node("distortion_model").ok();
    let ros = model.is_some() || node("camera_name").is_ok();
    let k = matrix(&node("camera_matrix")?, "camera_matrix")?;
    let coeffs = match node("distortion_coefficients") {
        Ok(n) => matrix(&n, "distortion_coefficients")?.2,
        Err(_) if model.is_none() => Vec::new(),
        Err(e) => return Err(e),
    };
    if let Some(m) = model {
        let model = m.to_string().map_err(|e| CameraFileError::Storage(one_line(&e.message)))?;
        match model.as_str() {
            "plumb_bob" | "rational_polynomial" | "" => {}
            other => {
                return Err(bad_key(
                    "distortion_model",
                    format!("{other:?} is not supported (plumb_bob or rational_polynomial)"),
                ))
            }
        }
    }
    let size = |key: &str| -> Result<u32, CameraFileError> {
        let n = node(key)?;
        let v = n.real().map_err(|e| bad_key(key, one_line(&e.message)))?;
        if !(v >= 1.0 && v <= 100_000.0 && v.fract() == 0.0) {
            return Err(bad_key(key, format!("{v} is not an image size in pixels")));
        }
        Ok(v as u32)
    };
    let (width, height) = (size("image_width")?, size("image_height")?);
    let (rows, cols, a) = k;
    if (rows, cols) != (3, 3) {
        return Err(bad_key("camera_matrix", format!("{rows}×{cols}, expected 3×3")));
    }
    let distortion = Distortion::from_coefficients(&coeffs).map_err(|e| bad_key("distortion_coefficients", e))?;
    let cam = from_matrix(&a, width, height, distortion)?;
    Ok((cam, if ros { CameraFormat::RosCameraInfo } else { CameraFormat::OpenCv }))
}

/// OpenCV's messages span lines; errors here are one.
fn one_line(s: &str) -> String {
    s.split_whitespace().collect::<Vec<_>>().join(" ")
}

/// A matrix node: an OpenCV matrix (`!!opencv-matrix`, `type_id="opencv-matrix"`) or a ROS
/// map `{rows, cols, data}`, or a plain sequence; (rows, cols, row-major data).
fn matrix(n: &FileNode, key: &str) -> Result<(usize, usize, Vec<f64>), CameraFileError> {
    let err = |why: String| bad_key(key, why);
    let data_node =
        if n.is_map().unwrap_or(false) { n.get("data").map_err(|e| err(one_line(&e.message)))? } else { n.clone() };
    if !data_node.is_seq().unwrap_or(false) {
        return Err(err("expected a matrix (rows, cols, data)".into()));
    }
    let len = data_node.size().map_err(|e| err(one_line(&e.message)))?;
    let mut data = Vec::with_capacity(len);
    for i in 0..len {
        let x = data_node.at(i as i32).map_err(|e| err(one_line(&e.message)))?;
        if !(x.is_real().unwrap_or(false) || x.is_int().unwrap_or(false)) {
            return Err(err(format!("element {i} is not a number")));
        }
        data.push(x.real().map_err(|e| err(one_line(&e.message)))?);
    }
    let dim = |name: &str| -> Result<Option<usize>, CameraFileError> {
        if !n.is_map().unwrap_or(false) {
            return Ok(None);
        }
        let d = n.get(name).map_err(|e| err(one_line(&e.message)))?;
        if d.is_none().unwrap_or(true) {
            return Ok(None);
        }
        Ok(Some(d.real().map_err(|e| err(one_line(&e.message)))? as usize))
    };
    let (rows, cols) = match (dim("rows")?, dim("cols")?) {
        (Some(r), Some(c)) => (r, c),
        _ if key == "camera_matrix" && len == 9 => (3, 3),
        _ => (1, len),
    };
    if rows * cols != len {
        return Err(err(format!("{rows}×{cols} but {len} numbers")));
    }
    if let Some(x) = data.iter().find(|x| !x.is_finite()) {
        return Err(err(format!("{x} is not finite")));
    }
    Ok((rows, cols, data))
}

/// K (row-major) as A of (52): fu = K₀₀, cot φ = −K₀₁/fu, fv = K₁₁ sin φ, (u0, v0) = (K₀₂, K₁₂).
fn from_matrix(k: &[f64], width: u32, height: u32, distortion: Distortion) -> Result<Intrinsics, CameraFileError> {
    let k22 = k[8];
    if !(k[3] == 0.0 && k[6] == 0.0 && k[7] == 0.0 && k22 != 0.0) {
        return Err(bad_key("camera_matrix", "not a calibration matrix [[fx, s, cx], [0, fy, cy], [0, 0, 1]]"));
    }
    let k: Vec<f64> = k.iter().map(|x| x / k22).collect();
    let (fu, s, u0, fy, v0) = (k[0], k[1], k[2], k[4], k[5]);
    if !(fu > 0.0 && fy > 0.0) {
        return Err(bad_key("camera_matrix", format!("singular or not a camera (fx = {fu}, fy = {fy})")));
    }
    let phi = f64::atan2(1.0, -s / fu);
    let cam = Intrinsics {
        fu_px: fu,
        fv_px: fy * phi.sin(),
        u0_px: u0,
        v0_px: v0,
        skew_angle_rad: phi,
        width_px: width,
        height_px: height,
        distortion,
    };
    cam.validate().map_err(|e| bad_key("camera_matrix", e))?;
    Ok(cam)
}

/// Writes an OpenCV FileStorage file (YAML, XML or JSON by the extension) with
/// `camera_matrix`, `distortion_coefficients` (k1, k2, p1, p2, k3[, k4, k5, k6]),
/// `image_width`, `image_height`, and any further numbers (e.g. the RMS reprojection error).
pub fn write_opencv(path: &Path, cam: &Intrinsics, extra: &[(&str, f64)]) -> Result<(), CameraFileError> {
    let write_error = |why: String| CameraFileError::Write { path: path.to_path_buf(), why };
    let err = |e: opencv::Error| write_error(one_line(&e.message));
    let mut fs = FileStorage::new(path.to_string_lossy().as_ref(), opencv::core::FileStorage_WRITE, "").map_err(err)?;
    if !fs.is_opened().map_err(err)? {
        return Err(write_error("cannot write".into()));
    }
    let a = cam.matrix();
    let rows: Vec<Vec<f64>> = (0..3).map(|r| (0..3).map(|c| a[(r, c)]).collect()).collect();
    fs.write_mat("camera_matrix", &opencv::core::Mat::from_slice_2d(&rows).map_err(err)?).map_err(err)?;
    let mut d = cam.distortion.coefficients();
    d.resize(d.len().max(5), 0.0);
    let col: Vec<Vec<f64>> = d.iter().map(|x| vec![*x]).collect();
    fs.write_mat("distortion_coefficients", &opencv::core::Mat::from_slice_2d(&col).map_err(err)?).map_err(err)?;
    fs.write_i32("image_width", cam.width_px as i32).map_err(err)?;
    fs.write_i32("image_height", cam.height_px as i32).map_err(err)?;
    for (k, v) in extra {
        fs.write_f64(k, *v).map_err(err)?;
    }
    fs.release().map_err(err)?;
    Ok(())
}

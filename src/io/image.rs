//! Gray images in and out of OpenCV: `Mat` conversions, image files (read, write, list in
//! natural order) and JPEG (encoding for compact logging; a round trip for what a camera's
//! compression does). The only users of OpenCV's imgcodecs besides the sources.

use std::path::{Path, PathBuf};

use opencv::core::{Mat, Vector};
use opencv::prelude::*;
use opencv::{imgcodecs, imgproc};

use crate::vision::image::GrayImage;

/// What reading, writing or converting an image can fail on (the sources wrap it, case by
/// case, into their own `ImageError`).
#[derive(Debug, thiserror::Error)]
pub enum ImageError {
    #[error("{0}: no such file or folder")]
    Missing(PathBuf),
    #[error("{0}: not a readable image")]
    NotAnImage(PathBuf),
    #[error("{0}: {1}")]
    Io(PathBuf, std::io::Error),
    #[error("OpenCV: {0}")]
    OpenCv(#[from] opencv::Error),
}

pub const IMAGE_EXTENSIONS: [&str; 9] = ["png", "jpg", "jpeg", "pgm", "ppm", "pnm", "bmp", "tif", "tiff"];

/// Is this an image file by its extension?
pub fn is_image_path(p: &Path) -> bool {
    p.extension()
        .and_then(|e| e.to_str())
        .map(|e| IMAGE_EXTENSIONS.contains(&e.to_ascii_lowercase().as_str()))
        .unwrap_or(false)
}

/// Lists the images of a folder in natural order (digit runs by value: "img2" < "img10").
pub fn list_images(dir: &Path) -> Result<Vec<PathBuf>, ImageError> {
    if !dir.exists() {
        return Err(ImageError::Missing(dir.to_path_buf()));
    }
    let rd = std::fs::read_dir(dir).map_err(|e| ImageError::Io(dir.to_path_buf(), e))?;
    let mut v: Vec<PathBuf> =
        rd.filter_map(|e| e.ok().map(|e| e.path())).filter(|p| p.is_file() && is_image_path(p)).collect();
    v.sort_by(|a, b| {
        natord::compare(
            &a.file_name().unwrap_or_default().to_string_lossy(),
            &b.file_name().unwrap_or_default().to_string_lossy(),
        )
    });
    Ok(v)
}

/// Converts an OpenCV Mat (gray, BGR or BGRA, 8-bit) to a [`GrayImage`].
pub fn gray_from_mat(m: &Mat) -> Result<GrayImage, ImageError> {
    // Convert only what needs converting; a continuous 8-bit gray Mat is copied once.
    let mut converted = Mat::default();
    let gray: &Mat = match m.channels() {
        1 => m,
        3 | 4 => {
            let code = if m.channels() == 3 { imgproc::COLOR_BGR2GRAY } else { imgproc::COLOR_BGRA2GRAY };
            imgproc::cvt_color(m, &mut converted, code, 0)?;
            &converted
        }
        _ => return Err(ImageError::OpenCv(opencv::Error::new(opencv::core::StsBadArg, "unsupported channel count"))),
    };
    let mut g8 = Mat::default();
    let gray: &Mat = if gray.depth() != opencv::core::CV_8U {
        let scale = if gray.depth() == opencv::core::CV_16U { 1.0 / 256.0 } else { 1.0 };
        gray.convert_to(&mut g8, opencv::core::CV_8U, scale, 0.0)?;
        &g8
    } else {
        gray
    };
    let (w, h) = (gray.cols() as u32, gray.rows() as u32);
    let pixels =
        if gray.is_continuous() { gray.data_bytes()?.to_vec() } else { gray.try_clone()?.data_bytes()?.to_vec() };
    Ok(GrayImage { width: w, height: h, pixels })
}

/// Converts an 8-bit gray, BGR or BGRA Mat into `out`, reusing its buffer: the colour
/// conversion writes straight into it (one pass over the pixels, no intermediate copy).
pub fn gray_into(m: &Mat, out: &mut GrayImage) -> Result<(), ImageError> {
    let (w, h) = (m.cols().max(0) as u32, m.rows().max(0) as u32);
    let code = match (m.channels(), m.depth()) {
        (1, opencv::core::CV_8U) => None,
        (3, opencv::core::CV_8U) => Some(imgproc::COLOR_BGR2GRAY),
        (4, opencv::core::CV_8U) => Some(imgproc::COLOR_BGRA2GRAY),
        _ => {
            *out = gray_from_mat(m)?;
            return Ok(());
        }
    };
    out.width = w;
    out.height = h;
    out.pixels.resize(w as usize * h as usize, 0);
    let want = out.pixels.as_ptr();
    let mut dst = Mat::new_rows_cols_with_data_mut(h as i32, w as i32, out.pixels.as_mut_slice())?;
    match code {
        Some(c) => imgproc::cvt_color(m, &mut dst, c, 0)?,
        None => m.copy_to(&mut dst)?,
    }
    if dst.data() != want {
        // OpenCV reallocated (it should not for a matching 8-bit gray header): copy back.
        let bytes = dst.data_bytes()?.to_vec();
        drop(dst);
        out.pixels.copy_from_slice(&bytes);
    }
    Ok(())
}

/// An OpenCV Mat view of a gray image (copied).
pub fn mat_from_gray(img: &GrayImage) -> Result<Mat, ImageError> {
    let m = Mat::new_rows_cols_with_data(img.height as i32, img.width as i32, &img.pixels)?;
    Ok(m.try_clone()?)
}

/// Reads one image file as gray.
pub fn read_gray(path: &Path) -> Result<GrayImage, ImageError> {
    if !path.exists() {
        return Err(ImageError::Missing(path.to_path_buf()));
    }
    let m =
        imgcodecs::imread(path, imgcodecs::IMREAD_UNCHANGED).map_err(|_| ImageError::NotAnImage(path.to_path_buf()))?;
    if m.empty() {
        return Err(ImageError::NotAnImage(path.to_path_buf()));
    }
    gray_from_mat(&m)
}

/// JPEG bytes of a gray image (quality 1–100), for compact image logging.
pub fn encode_jpeg(img: &GrayImage, quality: i32) -> Result<Vec<u8>, ImageError> {
    let m = mat_from_gray(img)?;
    let mut buf = Vector::<u8>::new();
    let params = Vector::<i32>::from_slice(&[imgcodecs::IMWRITE_JPEG_QUALITY, quality.clamp(1, 100)]);
    imgcodecs::imencode(".jpg", &m, &mut buf, &params)?;
    Ok(buf.to_vec())
}

/// A gray image through JPEG at quality 1–100 and back (OpenCV's codec): what a camera's or a
/// stream's compression does to it.
pub fn jpeg_round_trip(img: &GrayImage, quality: i32) -> Result<GrayImage, ImageError> {
    let bytes = encode_jpeg(img, quality)?;
    let m = imgcodecs::imdecode(&Vector::<u8>::from_slice(&bytes), imgcodecs::IMREAD_GRAYSCALE)?;
    gray_from_mat(&m)
}

/// Writes a gray image (format by extension).
pub fn write_gray(path: &Path, img: &GrayImage) -> Result<(), ImageError> {
    let m = mat_from_gray(img)?;
    let ok = imgcodecs::imwrite(path, &m, &Vector::new())?;
    if !ok {
        return Err(ImageError::NotAnImage(path.to_path_buf()));
    }
    Ok(())
}

//! `sensor_msgs/Image` → [`GrayImage`], and `sensor_msgs/CameraInfo` → [`Intrinsics`] checked
//! against the plan's camera.
//!
//! Colour and Bayer conversions go through OpenCV's `cvtColor`, the same code and
//! fixed-point weights the video path uses, so an `rgb8`/`bgr8` frame gives the very gray
//! image `vsrun --video` would. `mono16` keeps its high byte (as cv_bridge's 16 → 8 bit
//! scaling does).

use opencv::core::Mat;
use opencv::imgproc;
use opencv::prelude::*;

use super::msg::{CameraInfo, CompressedImage, Image};
use crate::core::camera::Intrinsics;
use crate::core::distortion::Distortion;
use crate::vision::image::GrayImage;

/// The encodings vservo reads, as `sensor_msgs/image_encodings` names them.
pub const ENCODINGS: [&str; 10] =
    ["mono8", "mono16", "rgb8", "bgr8", "rgba8", "bgra8", "bayer_rggb8", "bayer_bggr8", "bayer_gbrg8", "bayer_grbg8"];

/// Bytes per pixel of an encoding vservo reads; None for any other.
fn bytes_per_pixel(encoding: &str) -> Option<usize> {
    Some(match encoding {
        "mono8" | "8UC1" | "bayer_rggb8" | "bayer_bggr8" | "bayer_gbrg8" | "bayer_grbg8" => 1,
        "mono16" | "16UC1" => 2,
        "rgb8" | "bgr8" | "8UC3" => 3,
        "rgba8" | "bgra8" | "8UC4" => 4,
        _ => return None,
    })
}

/// An image message vservo cannot read: its encoding, sizes, step, data, or (compressed) bytes.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum ImageError {
    #[error("image encoding {0:?} is not one vservo reads ({list})", list = ENCODINGS.join(", "))]
    Encoding(String),
    #[error("image size {width}×{height} px is not 1..=100000 each way")]
    Size { width: u32, height: u32 },
    #[error("image size overflows")]
    Overflow,
    #[error("image step {step} bytes is shorter than a row of {width} px × {bytes_per_pixel} bytes")]
    Step { step: u32, width: u32, bytes_per_pixel: usize },
    /// A header that claims a frame far larger than what came: another fault than a short one.
    #[error("image claims {width}×{height} px of {encoding} ({need} bytes) but holds {got} bytes")]
    Claims { width: u32, height: u32, encoding: String, need: usize, got: usize },
    #[error("image data holds {got} bytes, {width}×{height} px of {encoding} with step {step} needs {need}")]
    ShortData { width: u32, height: u32, encoding: String, step: u32, need: usize, got: usize },
    #[error("converting {encoding} to gray: {why}")]
    Conversion { encoding: String, why: String },
    #[error("compressed image format {0:?} is a depth image, not one vservo reads (jpeg, png of mono or colour)")]
    CompressedDepth(String),
    #[error("compressed image holds no data")]
    CompressedEmpty,
    #[error("compressed image ({format:?}) does not decode: {why}")]
    CompressedUndecodable { format: String, why: String },
    #[error("compressed image ({format:?}, {bytes} bytes) is not a JPEG or PNG OpenCV decodes")]
    CompressedNotImage { format: String, bytes: usize },
    #[error("compressed image: {0}")]
    CompressedConversion(String),
}

impl ImageError {
    /// What kind of fault it is, for counting alike messages together: the encoding (with its
    /// name: `encoding "32FC1"`), the size, the step, the data, a compressed image that does
    /// not decode.
    pub fn kind(&self) -> String {
        match self {
            ImageError::Encoding(e) => format!("encoding {e:?}"),
            ImageError::Size { .. } | ImageError::Overflow => "size".into(),
            ImageError::Step { .. } => "step".into(),
            ImageError::Claims { .. } => "claimed size".into(),
            ImageError::ShortData { .. } => "data".into(),
            ImageError::Conversion { .. } => "conversion".into(),
            ImageError::CompressedDepth(_) => "compressed format".into(),
            ImageError::CompressedEmpty
            | ImageError::CompressedUndecodable { .. }
            | ImageError::CompressedNotImage { .. }
            | ImageError::CompressedConversion(_) => "compressed data".into(),
        }
    }
}

/// Converts one image message to gray into `out` (its buffer reused). Errors are one line
/// naming what is wrong with the message.
pub fn gray_from_image(msg: &Image, out: &mut GrayImage) -> Result<(), ImageError> {
    let Some(bpp) = bytes_per_pixel(&msg.encoding) else {
        return Err(ImageError::Encoding(msg.encoding.clone()));
    };
    let (w, h) = (msg.width as usize, msg.height as usize);
    if w == 0 || h == 0 || w > 100_000 || h > 100_000 {
        return Err(ImageError::Size { width: msg.width, height: msg.height });
    }
    let step = msg.step as usize;
    let row = w.checked_mul(bpp).ok_or(ImageError::Overflow)?;
    if step < row {
        return Err(ImageError::Step { step: msg.step, width: msg.width, bytes_per_pixel: bpp });
    }
    let need = step.checked_mul(h - 1).and_then(|n| n.checked_add(row)).ok_or(ImageError::Overflow)?;
    if msg.data.len() < need && need > 1 << 28 {
        return Err(ImageError::Claims {
            width: msg.width,
            height: msg.height,
            encoding: msg.encoding.clone(),
            need,
            got: msg.data.len(),
        });
    }
    if msg.data.len() < need {
        return Err(ImageError::ShortData {
            width: msg.width,
            height: msg.height,
            encoding: msg.encoding.clone(),
            step: msg.step,
            need,
            got: msg.data.len(),
        });
    }
    out.width = msg.width;
    out.height = msg.height;
    out.pixels.resize(w * h, 0);
    let rows = |r: usize| &msg.data[r * step..r * step + row];
    match bpp {
        1 if !msg.encoding.starts_with("bayer") => {
            for r in 0..h {
                out.pixels[r * w..(r + 1) * w].copy_from_slice(rows(r));
            }
            Ok(())
        }
        2 => {
            // The high byte of each sample, in the message's byte order.
            let hi = if msg.is_bigendian != 0 { 0 } else { 1 };
            for r in 0..h {
                let src = rows(r);
                for (d, s) in out.pixels[r * w..(r + 1) * w].iter_mut().zip(src.chunks_exact(2)) {
                    *d = s[hi];
                }
            }
            Ok(())
        }
        _ => convert_with_opencv(msg, bpp, out)
            .map_err(|e| ImageError::Conversion { encoding: msg.encoding.clone(), why: e.message }),
    }
}

/// Decodes a `sensor_msgs/CompressedImage` (JPEG or PNG, whatever its `format` says of the
/// pixels inside) to gray with OpenCV's `imdecode`, then the conversion an image file of the
/// same bytes gets (`io::image::read_gray`): a bag of JPEGs gives what a folder of them gives.
pub fn gray_from_compressed(msg: &CompressedImage) -> Result<GrayImage, ImageError> {
    let lower = msg.format.to_ascii_lowercase();
    if lower.contains("compresseddepth") || lower.contains("32fc1") || lower.contains("16uc1") {
        return Err(ImageError::CompressedDepth(msg.format.clone()));
    }
    if msg.data.is_empty() {
        return Err(ImageError::CompressedEmpty);
    }
    let bytes = opencv::core::Vector::<u8>::from_slice(&msg.data);
    let m = opencv::imgcodecs::imdecode(&bytes, opencv::imgcodecs::IMREAD_UNCHANGED)
        .map_err(|e| ImageError::CompressedUndecodable { format: msg.format.clone(), why: e.message })?;
    if m.empty() {
        return Err(ImageError::CompressedNotImage { format: msg.format.clone(), bytes: msg.data.len() });
    }
    crate::io::image::gray_from_mat(&m).map_err(|e| ImageError::CompressedConversion(e.to_string()))
}

/// Colour and Bayer frames through `cvtColor` (the rows copied out when padded).
fn convert_with_opencv(msg: &Image, bpp: usize, out: &mut GrayImage) -> opencv::Result<()> {
    let (w, h, step) = (msg.width as usize, msg.height as usize, msg.step as usize);
    let code = match msg.encoding.as_str() {
        "rgb8" => imgproc::COLOR_RGB2GRAY,
        "bgr8" | "8UC3" => imgproc::COLOR_BGR2GRAY,
        "rgba8" => imgproc::COLOR_RGBA2GRAY,
        "bgra8" | "8UC4" => imgproc::COLOR_BGRA2GRAY,
        // ROS names a Bayer pattern by its first two rows' first two pixels; OpenCV by the
        // second row's second and third: ROS rggb is OpenCV's BayerBG.
        "bayer_rggb8" => imgproc::COLOR_BayerBG2GRAY,
        "bayer_bggr8" => imgproc::COLOR_BayerRG2GRAY,
        "bayer_gbrg8" => imgproc::COLOR_BayerGR2GRAY,
        "bayer_grbg8" => imgproc::COLOR_BayerGB2GRAY,
        _ => unreachable!("checked by bytes_per_pixel"),
    };
    let packed;
    let data: &[u8] = if step == w * bpp {
        &msg.data[..w * bpp * h]
    } else {
        packed = (0..h).flat_map(|r| msg.data[r * step..r * step + w * bpp].iter().copied()).collect::<Vec<u8>>();
        &packed
    };
    let src = Mat::new_rows_cols_with_data(h as i32, (w * bpp) as i32, data)?;
    let src = src.reshape(bpp as i32, h as i32)?;
    let mut dst = Mat::default();
    imgproc::cvt_color(&src, &mut dst, code, 0)?;
    out.pixels.copy_from_slice(dst.data_bytes()?);
    Ok(())
}

/// How a `CameraInfo` compares with the plan's camera.
#[derive(Debug, PartialEq)]
pub enum CameraCheck {
    /// Within 1 % (focal lengths, principal point as a fraction of the image), same size
    /// and lens model.
    Agrees,
    /// Close but not equal: the plan's camera is used, the difference said.
    Differs(String),
    /// Another camera (size, or K more than 10 % off): the run cannot use these frames.
    Conflicts(String),
}

/// A `CameraInfo` that is not a camera.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum CameraInfoError {
    /// D has coefficients the lens model does not take.
    #[error("CameraInfo D: {0}")]
    Distortion(String),
    /// K is not a usable camera (non-positive focal lengths, centre outside the image…).
    #[error("CameraInfo K: {0}")]
    NotACamera(String),
}

/// The intrinsics a `CameraInfo` carries: K, and D for `plumb_bob` / `rational_polynomial`
/// (another model: none, and said by the check).
pub fn intrinsics_from_info(info: &CameraInfo) -> Result<Intrinsics, CameraInfoError> {
    let k = &info.k;
    let distortion = match info.distortion_model.as_str() {
        "plumb_bob" | "rational_polynomial" if info.d.iter().any(|&c| c != 0.0) => {
            Distortion::from_coefficients(&info.d).map_err(|e| CameraInfoError::Distortion(e.to_string()))?
        }
        _ => Distortion::default(),
    };
    let skew =
        if k[1] == 0.0 { std::f64::consts::FRAC_PI_2 } else { (-k[0] / k[1]).atan().rem_euclid(std::f64::consts::PI) };
    let sin = skew.sin();
    let cam = Intrinsics {
        fu_px: k[0],
        fv_px: k[4] * sin,
        u0_px: k[2],
        v0_px: k[5],
        skew_angle_rad: skew,
        width_px: info.width,
        height_px: info.height,
        distortion,
    };
    cam.validate().map_err(|e| CameraInfoError::NotACamera(e.to_string()))?;
    Ok(cam)
}

/// Compares a `CameraInfo` with the plan's camera.
pub fn check_camera_info(info: &CameraInfo, plan: &Intrinsics) -> CameraCheck {
    if (info.width, info.height) != (plan.width_px, plan.height_px) && info.width != 0 {
        return CameraCheck::Conflicts(format!(
            "CameraInfo is {}×{} px but the plan's camera is {}×{} px",
            info.width, info.height, plan.width_px, plan.height_px
        ));
    }
    if info.k.iter().all(|&v| v == 0.0) {
        return CameraCheck::Differs(
            "CameraInfo carries no K (an uncalibrated camera): the plan's camera is used".into(),
        );
    }
    let cam = match intrinsics_from_info(info) {
        Ok(c) => c,
        Err(e) => return CameraCheck::Conflicts(e.to_string()),
    };
    let rel = |a: f64, b: f64| (a - b).abs() / b.abs().max(1e-9);
    let size = plan.width_px.max(plan.height_px) as f64;
    let worst = [
        ("f_u", rel(cam.fu_px, plan.fu_px)),
        ("f_v", rel(cam.fv_px, plan.fv_px)),
        ("u_0", (cam.u0_px - plan.u0_px).abs() / size),
        ("v_0", (cam.v0_px - plan.v0_px).abs() / size),
    ]
    .into_iter()
    .max_by(|a, b| a.1.total_cmp(&b.1))
    .unwrap_or(("", 0.0));
    let k_text = format!(
        "CameraInfo K (f {:.1}, {:.1}; c {:.1}, {:.1} px) against the plan's (f {:.1}, {:.1}; c {:.1}, {:.1} px)",
        cam.fu_px, cam.fv_px, cam.u0_px, cam.v0_px, plan.fu_px, plan.fv_px, plan.u0_px, plan.v0_px
    );
    if worst.1 > 0.10 {
        return CameraCheck::Conflicts(format!(
            "{k_text}: {} is {:.0} % off, another camera or another calibration; refit the plan with this camera",
            worst.0,
            worst.1 * 100.0
        ));
    }
    let lens_known = matches!(info.distortion_model.as_str(), "plumb_bob" | "rational_polynomial" | "");
    let mut notes = Vec::new();
    if worst.1 > 0.01 {
        notes.push(format!("{k_text}: {} is {:.1} % off", worst.0, worst.1 * 100.0));
    }
    if !lens_known {
        notes.push(format!(
            "distortion model {:?} is not one vservo reads (plumb_bob, rational_polynomial)",
            info.distortion_model
        ));
    } else {
        let (a, b) = (cam.distortion.coefficients(), plan.distortion.coefficients());
        let n = a.len().max(b.len());
        let get = |v: &[f64], i: usize| v.get(i).copied().unwrap_or(0.0);
        if (0..n).any(|i| (get(&a, i) - get(&b, i)).abs() > 1e-3) {
            notes.push(format!("CameraInfo D {a:?} differs from the plan's lens {b:?}"));
        }
    }
    if notes.is_empty() {
        CameraCheck::Agrees
    } else {
        CameraCheck::Differs(format!("{}; the plan's camera is used", notes.join("; ")))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn image(encoding: &str, w: u32, h: u32, step: u32, data: Vec<u8>) -> Image {
        Image { encoding: encoding.into(), width: w, height: h, step, data, ..Default::default() }
    }

    #[test]
    fn mono8_with_padded_rows_is_copied_row_by_row() {
        let msg = image("mono8", 3, 2, 4, vec![1, 2, 3, 99, 4, 5, 6]);
        let mut g = GrayImage::new(0, 0, 0);
        gray_from_image(&msg, &mut g).unwrap();
        assert_eq!((g.width, g.height, g.pixels), (3, 2, vec![1, 2, 3, 4, 5, 6]));
    }

    #[test]
    fn colour_of_equal_channels_is_that_gray_and_channel_order_is_honoured() {
        let mut g = GrayImage::new(0, 0, 0);
        let gray: Vec<u8> = (0..12).map(|i| i * 20).collect();
        let rgb: Vec<u8> = gray.iter().flat_map(|&v| [v, v, v]).collect();
        gray_from_image(&image("rgb8", 4, 3, 12, rgb), &mut g).unwrap();
        assert_eq!(g.pixels, gray);
        // Pure red: RGB and BGR give different grays (0.299 against 0.114 of 255).
        let red = |enc| {
            let mut g = GrayImage::new(0, 0, 0);
            gray_from_image(&image(enc, 1, 1, 3, vec![255, 0, 0]), &mut g).unwrap();
            g.pixels[0]
        };
        assert_eq!((red("rgb8"), red("bgr8")), (76, 29));
    }

    #[test]
    fn mono16_keeps_the_high_byte_in_either_byte_order() {
        let mut g = GrayImage::new(0, 0, 0);
        gray_from_image(&image("mono16", 2, 1, 4, vec![0x34, 0x12, 0xff, 0xab]), &mut g).unwrap();
        assert_eq!(g.pixels, vec![0x12, 0xab]);
        let mut be = image("mono16", 2, 1, 4, vec![0x12, 0x34, 0xab, 0xff]);
        be.is_bigendian = 1;
        gray_from_image(&be, &mut g).unwrap();
        assert_eq!(g.pixels, vec![0x12, 0xab]);
    }

    #[test]
    fn bayer_of_a_flat_scene_is_flat() {
        let mut g = GrayImage::new(0, 0, 0);
        gray_from_image(&image("bayer_rggb8", 8, 6, 8, vec![128; 48]), &mut g).unwrap();
        assert!(g.pixels.iter().all(|&p| p.abs_diff(128) <= 1), "{:?}", g.pixels);
    }

    #[test]
    fn bad_messages_are_one_line_errors_naming_the_fault() {
        let mut g = GrayImage::new(0, 0, 0);
        assert_eq!(
            gray_from_image(&image("yuv422", 2, 2, 4, vec![0; 8]), &mut g),
            Err(ImageError::Encoding("yuv422".into()))
        );
        let e = gray_from_image(&image("yuv422", 2, 2, 4, vec![0; 8]), &mut g).unwrap_err().to_string();
        assert!(e.contains("\"yuv422\"") && e.contains("mono8"), "{e}");
        let e = gray_from_image(&image("mono8", 4, 4, 4, vec![0; 15]), &mut g).unwrap_err().to_string();
        assert!(e.contains("15 bytes") && e.contains("needs 16"), "{e}");
        let e = gray_from_image(&image("rgb8", 4, 4, 8, vec![0; 64]), &mut g).unwrap_err().to_string();
        assert!(e.contains("shorter than a row"), "{e}");
        let e = gray_from_image(&image("mono8", 0, 4, 0, vec![]), &mut g).unwrap_err().to_string();
        assert!(e.contains("0×4"), "{e}");
        let e = gray_from_image(&image("mono8", 1 << 16, 1 << 16, u32::MAX, vec![]), &mut g).unwrap_err().to_string();
        assert!(e.contains("claims") || e.contains("overflows"), "{e}");
        // Kinds, for counting alike faults together.
        let mut kind =
            |enc: &str, w, h, step, n| gray_from_image(&image(enc, w, h, step, vec![0; n]), &mut g).unwrap_err().kind();
        assert_eq!(kind("32FC1", 2, 2, 8, 16), "encoding \"32FC1\"");
        assert_eq!(kind("yuv422_yuy2", 2, 2, 4, 8), "encoding \"yuv422_yuy2\"");
        assert_eq!(kind("mono8", 4, 0, 4, 0), "size");
        assert_eq!(kind("mono8", 4, 4, 2, 16), "step");
        assert_eq!(kind("mono8", 60000, 60000, 60000, 10), "claimed size");
        assert_eq!(kind("mono8", 4, 4, 4, 10), "data");
        let c = CompressedImage { format: "jpeg".into(), data: vec![1, 2, 3], ..Default::default() };
        assert_eq!(gray_from_compressed(&c).unwrap_err().kind(), "compressed data");
    }

    fn info_of(cam: &Intrinsics) -> CameraInfo {
        CameraInfo {
            width: cam.width_px,
            height: cam.height_px,
            distortion_model: "plumb_bob".into(),
            d: vec![0.0; 5],
            k: [cam.fu_px, 0.0, cam.u0_px, 0.0, cam.fv_px, cam.v0_px, 0.0, 0.0, 1.0],
            ..Default::default()
        }
    }

    #[test]
    fn camera_info_is_checked_against_the_plan() {
        let cam = Intrinsics::paper();
        let info = info_of(&cam);
        assert_eq!(check_camera_info(&info, &cam), CameraCheck::Agrees);
        let back = intrinsics_from_info(&info).unwrap();
        assert!((back.fu_px - cam.fu_px).abs() < 1e-9 && (back.skew_angle_rad - cam.skew_angle_rad).abs() < 1e-12);
        let mut near = info.clone();
        near.k[0] *= 1.03;
        assert!(matches!(check_camera_info(&near, &cam), CameraCheck::Differs(m) if m.contains("f_u is 3.0 %")));
        let mut far = info.clone();
        far.k[4] *= 1.5;
        assert!(matches!(check_camera_info(&far, &cam), CameraCheck::Conflicts(m) if m.contains("f_v is 50 %")));
        let mut other = info.clone();
        other.width = 640;
        assert!(matches!(check_camera_info(&other, &cam), CameraCheck::Conflicts(m) if m.contains("640×")));
        let mut lens = info.clone();
        lens.d = vec![-0.2, 0.05, 0.0, 0.0, 0.0];
        assert!(matches!(check_camera_info(&lens, &cam), CameraCheck::Differs(m) if m.contains("D [")));
        let mut fish = info;
        fish.distortion_model = "equidistant".into();
        assert!(matches!(check_camera_info(&fish, &cam), CameraCheck::Differs(m) if m.contains("equidistant")));
    }
}

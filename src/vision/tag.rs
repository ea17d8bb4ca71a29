//! What a detection is, apart from how it is made: the chosen tag's corners in the order of
//! s_1..s_4 with id, Hamming distance and decision margin; whose corners they are (the edge
//! fits', libapriltag's or a blend) and the rule that chooses; how the tag was found (a window
//! or the full frame) and why a window fell back. Plain Rust: the runner (`run::step`)
//! takes these without libapriltag, so the light build has it too.

use nalgebra::Point2;
use serde::{Deserialize, Serialize};

/// One accepted tag detection, corners ordered as s_1..s_4.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TagCorners {
    pub id: u32,
    pub hamming: u32,
    pub decision_margin: f32,
    /// Corners in pixels (vservo convention), `corners[i]` is the image of s_{i+1}.
    pub corners: [Point2<f64>; 4],
    /// The corners were refined by the edge fits (else they are the library's).
    #[serde(default)]
    pub refined: bool,
    /// How the edge fits went, when they ran to the end, and which corners that chose.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub quality: Option<CornerQuality>,
}

/// Whose corners a tag's are.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CornerSource {
    /// The edge fits' ([`crate::vision::corners`]).
    Refined,
    /// A weighted mean of the edge fits' and libapriltag's.
    Blend,
    /// libapriltag's.
    Library,
}

/// What the edge fits of one tag measured and what it chose.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct CornerQuality {
    pub used: CornerSource,
    /// The edge fits' weight in the corners used (1: refined, 0: libapriltag's).
    pub weight: f64,
    #[serde(flatten)]
    pub fit: crate::vision::corners::EdgeFit,
    /// The edge fits' corners, whatever was used.
    #[serde(skip, default = "no_corners")]
    pub fitted: [Point2<f64>; 4],
}

fn no_corners() -> [Point2<f64>; 4] {
    [Point2::origin(); 4]
}

/// The least libapriltag's corner σ is taken to be (px): its error where the fits are not
/// clean — 0.09–0.10 px RMS under sensor noise, demosaicking and low light in the study, 0.089
/// on the bundled H.264 clip (0.07 on sharp renders, where the fits stand alone anyway). At
/// 0.07 the blend leaned on libapriltag more than its error earns: the clip's R̄ p90 0.567°
/// against 0.496° with the fits alone, the study's Bayer case 0.080 px against the fits' 0.061.
pub const LIBRARY_SIGMA_PX: f64 = 0.1;

/// The edge fits' corner error as their residuals predict it (px): 1.5 × the RMS residual of
/// the edge points (the study's ratio of corner error to residual is 0.9–1.5 wherever noise,
/// compression or demosaicking dominate; JPEG's blocks correlate the residuals most).
pub fn fit_sigma_px(fit: &crate::vision::corners::EdgeFit) -> f64 {
    // Residuals up to 0.02 px are a clean image's (sharp renders: 0.004–0.018 px, their
    // corners good to 0.003–0.006 px whatever the residual): no error is read into them, and
    // the full reading is reached at 0.04 px.
    let r = fit.residual_px;
    1.5 * r * ((r - CLEAN_RESIDUAL_PX) / CLEAN_RESIDUAL_PX).clamp(0.0, 1.0)
}

/// Edge-fit residuals (px RMS) up to which an image counts as clean ([`fit_sigma_px`]).
pub const CLEAN_RESIDUAL_PX: f64 = 0.02;

/// Cells narrower than this (px, [`EdgeFit::cell_px`]: across the side where the tag is
/// narrowest) leave no room for the edge profiles (±2 px about the edge, re-centred in
/// ±1.5 px) inside the border cell: the fits are not used (the study: tag36h11 of 20 px,
/// 2.5 px cells, 0.35 px RMS against libapriltag's 0.12; 30 px, 3.75 px cells, 0.01; a photo's
/// tag seen obliquely, 45 by 21 px, its cells 2.6 px across its long sides, beside a cube's
/// edge: its fits moved a corner 1.1 px).
///
/// [`EdgeFit::cell_px`]: crate::vision::corners::EdgeFit::cell_px
pub const MIN_CELL_PX: f64 = 2.75;

/// The corners to use from libapriltag's and the edge fits': their inverse-variance mean.
/// The fits' variance is [`fit_sigma_px`]²; the library's is what is left of the two's mean
/// squared disagreement once twice the fits' variance is taken out (their errors are
/// independent — quad fitting on a segmentation against line fits to gray levels — but a fit
/// whose residuals are large is the likelier cause of a disagreement), at least
/// [`LIBRARY_SIGMA_PX`]². A weight within 5 % of 1 or 0 uses one of them alone; cells under
/// [`MIN_CELL_PX`] use libapriltag's.
pub fn choose(
    library: &[Point2<f64>; 4],
    fitted: &[Point2<f64>; 4],
    fit: crate::vision::corners::EdgeFit,
) -> ([Point2<f64>; 4], CornerQuality) {
    let d2 = (0..4).map(|i| (fitted[i] - library[i]).norm_squared()).sum::<f64>() / 4.0;
    let sf2 = fit_sigma_px(&fit).powi(2);
    let sl2 = (d2 - 2.0 * sf2).max(LIBRARY_SIGMA_PX * LIBRARY_SIGMA_PX);
    let mut weight = if fit.cell_px < MIN_CELL_PX { 0.0 } else { sl2 / (sl2 + sf2) };
    let used = if weight >= 0.95 {
        weight = 1.0;
        CornerSource::Refined
    } else if weight <= 0.05 {
        weight = 0.0;
        CornerSource::Library
    } else {
        CornerSource::Blend
    };
    let mut out = *library;
    for i in 0..4 {
        out[i] = library[i] + (fitted[i] - library[i]) * weight;
    }
    (out, CornerQuality { used, weight, fit, fitted: *fitted })
}

impl TagCorners {
    /// Tag `id`'s corners from another detector (or any source of four corners, `corners[i]`
    /// the image of s_{i+1}, pixel centres at integers): no Hamming distance or margin, not
    /// refined.
    pub fn new(id: u32, corners: [Point2<f64>; 4]) -> Self {
        Self { id, hamming: 0, decision_margin: 0.0, corners, refined: false, quality: None }
    }

    /// Moves the corners by (−du, −dv) (see [`Detection::shifted_back`]).
    pub fn shift_back(&mut self, du: f64, dv: f64) {
        for p in &mut self.corners {
            p.x -= du;
            p.y -= dv;
        }
    }
}

/// Result of looking for the configured tag in one frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "status", rename_all = "snake_case")]
pub enum Detection {
    Found(TagCorners),
    /// The tag was not seen; `others` tags of the family were (rejected or other ids).
    NotFound {
        others: usize,
    },
    /// The id was seen `count` times: which one is the target is unknown.
    Ambiguous {
        count: usize,
    },
}

impl Detection {
    /// The same detection with its corners moved by (−du, −dv): from the pixels of an image
    /// whose (du, dv) is this camera's (0, 0) (a larger synthetic sensor) into the camera's.
    pub fn shifted_back(self, du: f64, dv: f64) -> Self {
        match self {
            Detection::Found(mut t) => {
                t.shift_back(du, dv);
                Detection::Found(t)
            }
            other => other,
        }
    }
}

/// How the tag of a frame was found (or looked for).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum FoundBy {
    /// In the predicted window.
    Window,
    /// In the whole frame.
    Full,
}

/// Why the full frame was searched instead of (or after) the window; in JSON the phrase
/// itself (e.g. "not found in the window").
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Fallback {
    /// The tracker is off (`--no-track`).
    TrackingOff,
    /// No detection to predict from (the first frame, or after a loss).
    NoPrevious,
    /// The last detection is older than `max_gap_secs`.
    TooOld,
    /// The predicted quad is degenerate.
    DegeneratePrediction,
    /// The predicted tag is near the image border.
    NearBorder,
    /// The window would cover most of the frame.
    WindowTooLarge,
    /// No tag of the board was found in the window.
    NoBoardTag,
    /// The corners found in the window did not refine.
    NotRefined,
    /// The decision margin dropped in the window.
    MarginDropped,
    /// The tag was not found in the window.
    NotFound,
    /// The id was seen twice in the window.
    SeenTwice,
}

impl Fallback {
    /// The phrase the JSON lines carry.
    pub fn text(self) -> &'static str {
        match self {
            Fallback::TrackingOff => "tracking off",
            Fallback::NoPrevious => "no previous detection",
            Fallback::TooOld => "previous detection too old",
            Fallback::DegeneratePrediction => "degenerate prediction",
            Fallback::NearBorder => "tag near the image border",
            Fallback::WindowTooLarge => "window would cover most of the frame",
            Fallback::NoBoardTag => "no tag of the board in the window",
            Fallback::NotRefined => "corners did not refine in the window",
            Fallback::MarginDropped => "decision margin dropped in the window",
            Fallback::NotFound => "not found in the window",
            Fallback::SeenTwice => "id seen twice in the window",
        }
    }
}

impl Serialize for Fallback {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.text())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vision::corners::EdgeFit;

    fn quad(d: f64) -> [Point2<f64>; 4] {
        [
            Point2::new(60.0 + d, 60.0),
            Point2::new(60.0, 10.0 - d),
            Point2::new(10.0 - d, 10.0),
            Point2::new(10.0, 60.0 + d),
        ]
    }

    fn fit(residual_px: f64, cell_px: f64) -> EdgeFit {
        EdgeFit { residual_px, cell_px, side_px: 8.0 * cell_px, points: 120, ..Default::default() }
    }

    #[test]
    fn clean_fits_are_used_alone_and_small_cells_not_at_all() {
        let (lib, fitted) = (quad(0.1), quad(0.0));
        let (c, q) = choose(&lib, &fitted, fit(0.01, 6.0));
        assert_eq!((q.used, q.weight), (CornerSource::Refined, 1.0));
        assert_eq!(c, fitted);
        let (c, q) = choose(&lib, &fitted, fit(0.01, 2.5));
        assert_eq!((q.used, q.weight), (CornerSource::Library, 0.0));
        assert_eq!(c, lib);
    }

    #[test]
    fn noisy_fits_are_blended_by_inverse_variance() {
        // Residual 0.08 px: σ_fit 0.12 px; the sets 0.1 px apart, so libapriltag's σ is its floor.
        let (lib, fitted) = (quad(0.1), quad(0.0));
        let (c, q) = choose(&lib, &fitted, fit(0.08, 6.0));
        let want = LIBRARY_SIGMA_PX.powi(2) / (LIBRARY_SIGMA_PX.powi(2) + 0.12f64.powi(2));
        assert_eq!(q.used, CornerSource::Blend);
        assert!((q.weight - want).abs() < 1e-12, "{} against {want}", q.weight);
        for i in 0..4 {
            assert!(((c[i] - lib[i]).norm() - want * (fitted[i] - lib[i]).norm()).abs() < 1e-12);
        }
        // Far apart with clean fits: libapriltag's is the one off, the fits are used.
        let (_, q) = choose(&quad(1.0), &fitted, fit(0.03, 6.0));
        assert_eq!(q.used, CornerSource::Refined);
    }
}

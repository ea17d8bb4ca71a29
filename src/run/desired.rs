//! vsplan's work on desired images, as a library: a folder or a bag of them fitted into a plan (each
//! image's corners detected and undistorted, the reference's pose by planar PnP, then
//! [`crate::io::plan::fit`]), and a source recorded into such a folder (frames, their times,
//! optionally the reference) with the tag looked for in each. The binary parses and reports.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};

use nalgebra::{Point2, Rotation3};

use crate::core::board::Board;
use crate::core::camera::Intrinsics;
use crate::core::desired::Smoothing;
use crate::core::geometry::homography::{self, HomographyError};
use crate::core::geometry::normal_from_r_star;
use crate::core::target::{TagFamily, Target};
use crate::io::image::{is_image_path, list_images, read_gray, write_gray};
use crate::io::plan::{self, DesiredInput, NoCorners, Plan, PlanError, RStarSource, Reference, TagSpec};
use crate::io::source::{Frame, FrameSource, ImageFolder, SourceError, Timing};
use crate::vision::detect::{DetectError, DetectorConfig, TagDetector};
use crate::vision::image::GrayImage;
use crate::vision::tag::Detection;

/// What fitting or recording desired images can fail on.
#[derive(Debug, thiserror::Error)]
pub enum DesiredError {
    #[error(transparent)]
    Source(#[from] SourceError),
    #[error(transparent)]
    Image(#[from] crate::io::image::ImageError),
    #[error(transparent)]
    Detect(#[from] DetectError),
    #[error("reference {path}: is {got_w}×{got_h} but the camera is {want_w}×{want_h}")]
    ReferenceSize { path: PathBuf, got_w: u32, got_h: u32, want_w: u32, want_h: u32 },
    #[error("reference {path}: {why}")]
    Reference { path: PathBuf, why: String },
    #[error("reference pose: {0}")]
    ReferencePose(#[from] HomographyError),
    #[error(transparent)]
    Plan(#[from] PlanError),
    #[error("{path}: {why}")]
    Folder { path: PathBuf, why: String },
    #[error("{0}: no frame recorded ({1} unreadable)")]
    NothingRecorded(String, u64),
    #[cfg(feature = "ros2")]
    #[error(transparent)]
    Bag(#[from] crate::io::bag::BagError),
    #[error(transparent)]
    Camera(#[from] crate::io::camera_file::CameraFileError),
    /// What was asked of the desired images does not go with them.
    #[error("{0}")]
    Input(String),
}

/// What `vsplan fit` is given of its desired images, before anything is read: a folder or a
/// bag, and what the options say of its topic, times, camera and reference.
#[derive(Clone, Debug, Default)]
pub struct FitInputs {
    /// A folder of images, or a rosbag2 (a folder with metadata.yaml, or an .mcap or .db3 file).
    pub input: PathBuf,
    pub bag_topic: Option<String>,
    pub fps: Option<f64>,
    pub timestamps: Option<PathBuf>,
    /// A camera file; else a bag's CameraInfo, else `camera.*` beside the images.
    pub camera: Option<PathBuf>,
    /// A reference image; else `reference.*` beside the images, else the first image.
    pub reference: Option<PathBuf>,
}

/// The desired images resolved: where they come from, the camera, the reference; and what to
/// say (the camera taken from a bag, a bag's CameraInfo that differs a little from --camera).
pub struct ResolvedInputs {
    pub frames: DesiredFrames,
    pub camera: Intrinsics,
    pub reference: ReferenceImage,
    pub notes: Vec<String>,
}

#[cfg(feature = "ros2")]
impl FitInputs {
    /// Finds out what the input is and what goes with it, by the one rule both tools use.
    pub fn resolve(&self) -> Result<ResolvedInputs, DesiredError> {
        let input = &self.input;
        let bad = |why: String| DesiredError::Input(why);
        let is_bag = input.exists() && crate::io::bag::looks_like_bag(input);
        if !is_bag && !input.is_dir() {
            return Err(bad(format!(
                "{}: neither a folder of images nor a rosbag2 (a folder with metadata.yaml, or an .mcap or .db3 file)",
                input.display()
            )));
        }
        if !is_bag && self.bag_topic.is_some() {
            return Err(bad(format!("--bag-topic applies to a rosbag2; {} is a folder of images", input.display())));
        }
        if is_bag && (self.fps.is_some() || self.timestamps.is_some()) {
            return Err(bad(
                "--fps and --timestamps apply to a folder of images; a bag's frames are timed by their stamps".into(),
            ));
        }
        // Where camera.* and reference.* are looked for: the folder, or the bag's folder.
        let dir = if input.is_file() {
            input.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."))
        } else {
            input.as_path()
        };
        let bag =
            if is_bag { Some(crate::io::bag::BagSource::open(input, self.bag_topic.as_deref(), false)?) } else { None };
        let info = bag.as_ref().and_then(|b| b.camera_info().cloned());
        let mut notes = Vec::new();
        let read_camera = |p: &Path| crate::io::camera_file::read(p).map(|(c, _)| c);
        let camera = match (&self.camera, &info) {
            (Some(p), _) => read_camera(p)?,
            (None, Some(i)) => {
                let c = crate::io::ros2::image::intrinsics_from_info(i)
                    .map_err(|e| bad(format!("{}: its CameraInfo: {e}", input.display())))?;
                notes.push(format!(
                    "the camera from the bag's CameraInfo ({}×{} px, f {:.1}, {:.1} px); --camera overrides",
                    c.width_px, c.height_px, c.fu_px, c.fv_px
                ));
                c
            }
            (None, None) => {
                let p = find_default(dir, "camera").ok_or_else(|| {
                    bad(format!(
                        "no camera: pass --camera (no camera.json/.yml/.yaml/.xml in {} or its parent{})",
                        dir.display(),
                        if is_bag { ", and the bag has no CameraInfo beside its images" } else { "" }
                    ))
                })?;
                read_camera(&p)?
            }
        };
        if let (Some(i), Some(_)) = (&info, &self.camera) {
            use crate::io::ros2::image::{check_camera_info, CameraCheck};
            match check_camera_info(i, &camera) {
                CameraCheck::Agrees => {}
                CameraCheck::Differs(m) => notes.push(format!("warning: the bag's {m}")),
                CameraCheck::Conflicts(m) => return Err(bad(format!("{}: {m}", input.display()))),
            }
        }
        let frames = match &bag {
            Some(b) => DesiredFrames::Bag { path: input.clone(), topic: Some(b.topic().to_string()) },
            None => DesiredFrames::Folder {
                dir: input.clone(),
                timing: Timing::for_folder(input, self.fps, self.timestamps.as_deref()),
            },
        };
        let reference = match self.reference.clone().or_else(|| find_default(dir, "reference")) {
            Some(r) => ReferenceImage::File(r),
            None => match &frames {
                DesiredFrames::Folder { dir, timing } => ReferenceImage::File(
                    ImageFolder::open(dir, timing)?
                        .files()
                        .first()
                        .cloned()
                        .ok_or_else(|| bad(format!("{}: no images", dir.display())))?,
                ),
                DesiredFrames::Bag { .. } => ReferenceImage::FirstFrame,
            },
        };
        Ok(ResolvedInputs { frames, camera, reference, notes })
    }
}

/// Where the desired images come from.
#[derive(Clone, Debug)]
pub enum DesiredFrames {
    /// A folder of image files, in natural name order, timed by `timing`.
    Folder { dir: PathBuf, timing: Timing },
    /// A rosbag2's image topic (`None`: its only one), timed by the images' stamps.
    #[cfg(feature = "ros2")]
    Bag { path: PathBuf, topic: Option<String> },
}

impl DesiredFrames {
    /// The frames, from the first.
    pub fn open(&self) -> Result<Box<dyn FrameSource + Send>, DesiredError> {
        Ok(match self {
            DesiredFrames::Folder { dir, timing } => Box::new(ImageFolder::open(dir, timing)?),
            #[cfg(feature = "ros2")]
            DesiredFrames::Bag { path, topic } => {
                Box::new(crate::io::bag::BagSource::open(path, topic.as_deref(), false)?)
            }
        })
    }

    /// The folder the images are in, or the bag's path.
    pub fn path(&self) -> &Path {
        match self {
            DesiredFrames::Folder { dir, .. } => dir,
            #[cfg(feature = "ros2")]
            DesiredFrames::Bag { path, .. } => path,
        }
    }
}

/// The reference image (p_i*, F*).
#[derive(Clone, Debug)]
pub enum ReferenceImage {
    /// An image file (not a sample even when it is among the desired images).
    File(PathBuf),
    /// The first desired frame (then not a sample).
    FirstFrame,
}

/// A file named `stem` (with a camera file's or an image's extension) in `dir` or its parent:
/// where `vsplan fit` finds `camera.*` and `reference.*` unless told.
pub fn find_default(dir: &Path, stem: &str) -> Option<PathBuf> {
    // "desired" given from its parent folder has the parent "": look in the absolute path.
    let abs = std::fs::canonicalize(dir).unwrap_or_else(|_| dir.to_path_buf());
    for d in [Some(abs.as_path()), abs.parent()].into_iter().flatten() {
        let Ok(rd) = std::fs::read_dir(d) else { continue };
        let mut v: Vec<PathBuf> = rd
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.file_stem().is_some_and(|s| s == stem) && p.is_file())
            .collect();
        v.sort();
        if stem == "camera" {
            v.retain(|p| {
                p.extension().is_some_and(|e| ["json", "yml", "yaml", "xml"].iter().any(|x| e.eq_ignore_ascii_case(x)))
            });
        } else {
            v.retain(|p| is_image_path(p));
        }
        if let Some(p) = v.into_iter().next() {
            return Some(p);
        }
    }
    None
}

/// The tag's (or the board's) corners in one image as ideal pinhole pixels (the lens's
/// distortion removed, (14)), in the order of the target points.
pub struct CornerFinder {
    detector: TagDetector,
    camera: Intrinsics,
    board: Option<Board>,
}

/// The tag looked for: a board's first one, else `tag`.
fn looked_for(tag: (TagFamily, u32), board: Option<&Board>) -> (TagFamily, u32) {
    board.map_or(tag, |b| (b.family, b.tags[0].id))
}

impl CornerFinder {
    pub fn new(camera: Intrinsics, tag: (TagFamily, u32), board: Option<Board>) -> Result<Self, DetectError> {
        let (family, tag_id) = looked_for(tag, board.as_ref());
        let detector = TagDetector::new(DetectorConfig { family, tag_id, camera: Some(camera), ..Default::default() })?;
        Ok(Self { detector, camera, board })
    }

    fn ideal(&self, p: &Point2<f64>) -> Result<Point2<f64>, NoCorners> {
        self.camera.ideal_from_seen(p).ok_or(NoCorners::BeyondLens { x: p.x, y: p.y })
    }

    /// The corners, or why there are none. A board's points are every tag's (those not seen
    /// completed through the homography of the seen ones, [`crate::core::board::complete`]).
    pub fn corners(&mut self, img: &GrayImage) -> Result<Vec<Point2<f64>>, NoCorners> {
        let why = |e: &dyn std::fmt::Display| NoCorners::Detector(e.to_string());
        let Some(board) = &self.board else {
            return match self.detector.detect(img).map_err(|e| why(&e))? {
                Detection::Found(t) => t.corners.iter().map(|p| self.ideal(p)).collect(),
                Detection::NotFound { others } => Err(NoCorners::TagNotFound { others }),
                Detection::Ambiguous { count } => Err(NoCorners::Ambiguous { count }),
            };
        };
        let (tags, _) = self.detector.detect_all(img).map_err(|e| why(&e))?;
        let found: Vec<(u32, [Point2<f64>; 4])> = tags.iter().map(|t| (t.id, t.corners)).collect();
        let view = board.match_tags(&found).map_err(|e| why(&e))?;
        let seen = view.seen.iter().map(|&(k, p)| self.ideal(&p).map(|q| (k, q))).collect::<Result<Vec<_>, _>>()?;
        crate::core::board::complete(&board.plane_points(), &seen).ok_or(NoCorners::BoardUndetermined)
    }
}

/// Desired images to fit into a plan.
pub struct FolderFit {
    pub frames: DesiredFrames,
    pub camera: Intrinsics,
    /// FAMILY:ID of the tag (a board's own when there is one).
    pub tag: (TagFamily, u32),
    pub tag_size_m: f64,
    pub board: Option<Board>,
    /// The reference image (p_i*, F*); it is not a sample even when it is in the folder.
    pub reference: ReferenceImage,
    /// R* given (no x_f* then); `None`: by planar PnP on the reference image.
    pub r_star: Option<Rotation3<f64>>,
    pub smoothing: Smoothing,
}

impl FolderFit {
    /// The plan: the reference's corners and pose, then every image's corners (an image that
    /// cannot be read, is of another size or shows no tag is a skipped sample, reported in
    /// the plan), fitted. `progress` is told the number of images, then called once each.
    pub fn run(&self, mut progress: impl FnMut(Option<u64>)) -> Result<Plan, DesiredError> {
        let camera = self.camera;
        let mut folder = self.frames.open()?;
        let mut finder = CornerFinder::new(camera, self.tag, self.board.clone())?;
        let (reference, exclude) = match &self.reference {
            ReferenceImage::File(path) => {
                (self.reference(&mut finder, path, read_gray(path)?)?, path.canonicalize().ok())
            }
            ReferenceImage::FirstFrame => {
                let first = loop {
                    match folder.next_frame() {
                        Ok(Some(f)) => break f,
                        Ok(None) => {
                            return Err(DesiredError::Folder {
                                path: self.frames.path().to_path_buf(),
                                why: "holds no images".into(),
                            })
                        }
                        Err(e) if e.is_bad_frame() => continue,
                        Err(e) => return Err(e.into()),
                    }
                };
                let name = if first.label.is_empty() { "frame 0".to_string() } else { first.label.clone() };
                (self.reference(&mut finder, Path::new(&name), first.image)?, None)
            }
        };
        let dir = match &self.frames {
            DesiredFrames::Folder { dir, .. } => Some(dir.clone()),
            #[cfg(feature = "ros2")]
            DesiredFrames::Bag { .. } => None,
        };
        let mut inputs = Vec::new();
        progress(folder.len_hint());
        loop {
            let fr = match folder.next_frame() {
                Ok(Some(f)) => f,
                Ok(None) => break,
                // An unreadable image is a skipped sample, reported with the others.
                Err(SourceError::BadFrame { time_secs, label, why, .. }) => {
                    inputs.push(DesiredInput { time_secs, image: label, corners: Err(NoCorners::Unreadable(why)) });
                    continue;
                }
                Err(e) => return Err(e.into()),
            };
            progress(None);
            if let (Some(_), Some(dir)) = (&exclude, &dir) {
                if dir.join(&fr.label).canonicalize().ok() == exclude {
                    continue;
                }
            }
            let corners = if (fr.image.width, fr.image.height) != (camera.width_px, camera.height_px) {
                Err(NoCorners::WrongSize {
                    width: fr.image.width,
                    height: fr.image.height,
                    camera_width: camera.width_px,
                    camera_height: camera.height_px,
                })
            } else {
                finder.corners(&fr.image)
            };
            inputs.push(DesiredInput { time_secs: fr.time_secs, image: fr.label, corners });
        }
        let (family, id) = looked_for(self.tag, self.board.as_ref());
        let size_m = self.board.as_ref().map_or(self.tag_size_m, |b| b.first_tag_size());
        let mut plan = plan::fit(camera, TagSpec { family, id, size_m }, reference, inputs, self.smoothing)?;
        plan.board = self.board.clone();
        Ok(plan)
    }

    /// The reference: its corners p_i*, R* (given, or by planar PnP with x_f*) and n*.
    fn reference(&self, finder: &mut CornerFinder, path: &Path, img: GrayImage) -> Result<Reference, DesiredError> {
        let path = &path.to_path_buf();
        let cam = &self.camera;
        if (img.width, img.height) != (cam.width_px, cam.height_px) {
            return Err(DesiredError::ReferenceSize {
                path: path.clone(),
                got_w: img.width,
                got_h: img.height,
                want_w: cam.width_px,
                want_h: cam.height_px,
            });
        }
        let corners =
            finder.corners(&img).map_err(|e| DesiredError::Reference { path: path.clone(), why: e.to_string() })?;
        let plane: Vec<Point2<f64>> = match &self.board {
            Some(b) => b.plane_points(),
            None => Target::square(self.tag_size_m).points.iter().map(|p| Point2::new(p.x, p.y)).collect(),
        };
        let pnp = homography::planar_pose(cam, &plane, &corners)?;
        let (r_star, r_star_source, x_f_star) = match self.r_star {
            Some(r) => (r, RStarSource::Given, None),
            None => (pnp.rotation.to_rotation_matrix(), RStarSource::PlanarPnp, Some(pnp.translation.vector)),
        };
        Ok(Reference {
            image: path.file_name().unwrap_or_default().to_string_lossy().into(),
            corners,
            r_star,
            r_star_source,
            x_f_star,
            n_star: normal_from_r_star(&r_star, &pnp.translation.vector),
        })
    }
}

/// A source recorded into a folder of desired images (`vsplan record`).
pub struct Recording {
    pub out_dir: PathBuf,
    pub tag: (TagFamily, u32),
    /// Stop after this many seconds of stream time.
    pub duration_secs: Option<f64>,
    /// Frame N also saved as reference.png in the folder's parent (never overwritten).
    pub reference: Option<u64>,
}

/// One recorded frame, for whoever watches: its number, stream time since the first frame,
/// image and the tag's corners when found.
pub struct Recorded<'a> {
    pub n: u64,
    pub time_secs: f64,
    pub image: &'a GrayImage,
    pub tag: Option<[Point2<f64>; 4]>,
}

/// What a recording wrote.
#[derive(Debug, Default)]
pub struct RecordSummary {
    pub frames: u64,
    pub found: u64,
    pub unreadable: u64,
    /// Where the reference went, when it was saved.
    pub reference: Option<PathBuf>,
}

impl Recording {
    /// Where the reference frame goes: reference.png beside the output folder.
    pub fn reference_path(&self) -> PathBuf {
        let abs = std::fs::canonicalize(&self.out_dir).unwrap_or_else(|_| self.out_dir.clone());
        abs.parent().unwrap_or(Path::new(".")).join("reference.png")
    }

    /// Creates the folder and checks that nothing is overwritten: it holds no images, and no
    /// reference.png is in the way when one is asked for.
    pub fn prepare(&self) -> Result<(), DesiredError> {
        let folder = |why: String| DesiredError::Folder { path: self.out_dir.clone(), why };
        std::fs::create_dir_all(&self.out_dir).map_err(|e| folder(e.to_string()))?;
        if !list_images(&self.out_dir)?.is_empty() {
            return Err(folder("already holds images; record into an empty folder".into()));
        }
        let r = self.reference_path();
        if self.reference.is_some() && r.exists() {
            return Err(DesiredError::Folder {
                path: r,
                why: "exists; not overwriting it (remove it, or leave out --reference)".into(),
            });
        }
        Ok(())
    }

    /// Records `src` until it ends, `stop` is set or the duration is reached: each frame a
    /// PNG, their times in timestamps.txt (written whole at the end, atomically), the tag
    /// looked for in each. An unreadable frame is skipped and said through `warn`;
    /// `each` sees every frame recorded.
    pub fn run(
        &self,
        src: &mut dyn FrameSource,
        stop: &AtomicBool,
        mut each: impl FnMut(&Recorded),
        mut warn: impl FnMut(&SourceError),
        name: &str,
    ) -> Result<RecordSummary, DesiredError> {
        let (family, tag_id) = self.tag;
        let mut det = TagDetector::new(DetectorConfig { family, tag_id, ..Default::default() })?;
        let reference_path = self.reference_path();
        let mut times = String::new();
        let mut sum = RecordSummary::default();
        let mut t0 = None::<f64>;
        let write = |path: &Path, img: &GrayImage| write_gray(path, img);
        while !stop.load(Ordering::SeqCst) {
            let fr: Frame = match src.next_frame() {
                Ok(Some(f)) => f,
                Ok(None) => break,
                Err(e) if e.is_bad_frame() => {
                    sum.unreadable += 1;
                    warn(&e);
                    continue;
                }
                Err(e) => return Err(e.into()),
            };
            let t = fr.time_secs - *t0.get_or_insert(fr.time_secs);
            if self.duration_secs.is_some_and(|d| t > d + 1e-9) {
                break;
            }
            let n = sum.frames;
            let file = format!("frame_{n:05}.png");
            write(&self.out_dir.join(&file), &fr.image)?;
            times += &format!("{file} {t:.6}\n");
            if self.reference == Some(n) {
                write(&reference_path, &fr.image)?;
                sum.reference = Some(reference_path.clone());
            }
            let tag = match det.detect(&fr.image) {
                Ok(Detection::Found(t)) => Some(t.corners),
                _ => None,
            };
            sum.found += tag.is_some() as u64;
            sum.frames += 1;
            each(&Recorded { n, time_secs: t, image: &fr.image, tag });
            src.recycle(fr.image);
        }
        // Atomically, so a half-written file never looks like a sequence's times.
        let tmp = self.out_dir.join("timestamps.txt.partial");
        std::fs::write(&tmp, &times)
            .and_then(|_| std::fs::rename(&tmp, self.out_dir.join("timestamps.txt")))
            .map_err(|e| DesiredError::Folder { path: self.out_dir.clone(), why: e.to_string() })?;
        if sum.frames == 0 {
            return Err(DesiredError::NothingRecorded(name.to_string(), sum.unreadable));
        }
        Ok(sum)
    }
}

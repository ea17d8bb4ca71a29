//! The synthetic source: the renderer looking at the simulated plant, each command moving it
//! (the loop closed through images), or the target points projected exactly (ideal features).

use super::{Frame, FramePool, FrameSource, IdealPoints, Sensor, SourceError};
use crate::core::control::Command;
use crate::sim::render::Renderer;
use crate::sim::Plant;
use crate::vision::image::GrayImage;

/// What the synthetic loop measures.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
pub enum Features {
    /// Render the target and detect it (the default).
    #[default]
    Images,
    /// The target points projected exactly (the paper's simulation): no rendering, no image
    /// boundary, any frame rate.
    Ideal,
}

/// The renderer looking at the plant: each frame is rendered at the plant's current pose;
/// the commanded velocities move the plant (closing the loop through images).
pub struct Synthetic {
    pub renderer: Renderer,
    pub plant: Plant,
    pub fps: f64,
    /// Plant integration steps per frame (the plant runs finer than the camera).
    pub substeps: u32,
    pub frames: u64,
    /// How the robot carries the target or camera (used when commands come in a robot frame).
    pub mounting: crate::core::robot::Mounting,
    /// Rendered images, or ideal features.
    pub features: Features,
    /// The target points projected with ideal features (s_1..s_4 of the tag, or a board's).
    pub target_points: Vec<nalgebra::Vector3<f64>>,
    index: u64,
    rendered_at: nalgebra::Isometry3<f64>,
    margin_px: u32,
    /// The camera's own image size.
    view: (u32, u32),
    spare: FramePool,
    /// Frame buffers handed back from other threads (the logger).
    returned: (std::sync::mpsc::Sender<GrayImage>, std::sync::mpsc::Receiver<GrayImage>),
}

impl Synthetic {
    pub fn new(renderer: Renderer, plant: Plant, fps: f64, duration_secs: f64) -> Result<Self, SourceError> {
        if !(fps.is_finite() && fps > 0.0) {
            return Err(SourceError::BadFps(fps));
        }
        let frames = (duration_secs * fps).round().max(0.0) as u64 + 1;
        let rendered_at = plant.cam_from_target;
        let view = (renderer.camera.width_px, renderer.camera.height_px);
        let target_points = crate::core::target::Target::square(renderer.tag_size_m).points;
        Ok(Self {
            renderer,
            plant,
            fps,
            substeps: 10,
            frames,
            mounting: Default::default(),
            features: Features::Images,
            target_points,
            index: 0,
            rendered_at,
            margin_px: 0,
            view,
            spare: FramePool::default(),
            returned: std::sync::mpsc::channel(),
        })
    }

    /// The plan's target (its tag, or its board) rendered by the plan's camera, the plant
    /// starting at `start` (camera from target) in `configuration`: what `vsrun --synthetic`
    /// runs. The target's background moves with it in hand (the camera sees the scene around
    /// the target move), and is fixed to the image for the fixed camera.
    pub fn for_plan(
        plan: &crate::io::plan::Plan,
        start: nalgebra::Isometry3<f64>,
        configuration: crate::core::control::Configuration,
        fps: f64,
        duration_secs: f64,
    ) -> Result<Self, SourceError> {
        let (bitmap, size_m) = match &plan.board {
            Some(b) => crate::vision::bitmap::board_bitmap(b).map_err(|e| SourceError::Target(e.to_string()))?,
            None => (
                crate::vision::bitmap::tag_bitmap(plan.tag.family, plan.tag.id)
                    .map_err(|e| SourceError::Target(e.to_string()))?,
                plan.tag.size_m,
            ),
        };
        let settings = crate::sim::render::RenderSettings {
            background_on_plane: configuration == crate::core::control::Configuration::CameraInHand,
            ..Default::default()
        };
        let renderer = Renderer::new(plan.camera, bitmap, size_m, settings);
        let mut s = Self::new(renderer, Plant::new(start, configuration), fps, duration_secs)?;
        s.target_points = plan.target().points;
        Ok(s)
    }

    /// Where other threads hand frame buffers back (see [`FrameSource::recycle`]).
    pub fn recycler(&self) -> std::sync::mpsc::Sender<GrayImage> {
        self.returned.0.clone()
    }

    /// Renders `margin_px` beyond the camera's bounds on every side (same focal length,
    /// principal point shifted) for detection; frames still show the camera's view.
    pub fn with_margin(mut self, margin_px: u32) -> Self {
        let c = &mut self.renderer.camera;
        c.u0_px += margin_px as f64;
        c.v0_px += margin_px as f64;
        c.width_px = self.view.0 + 2 * margin_px;
        c.height_px = self.view.1 + 2 * margin_px;
        self.margin_px = margin_px;
        self
    }

    /// The command applied until the next frame: the plant moves under it (a zero-order
    /// hold). `robot`: the same command in a robot frame, when one was asked for (the plant
    /// then moves by it, through its own kinematics).
    pub fn feedback(&mut self, command: &Command, robot: Option<&crate::core::robot::RobotTwist>) {
        // Zero-order hold over one frame period.
        let n = self.substeps.max(1);
        let dt = 1.0 / (self.fps * n as f64);
        for _ in 0..n {
            match robot {
                Some(tw) => self.plant.step_robot(tw, &self.mounting, dt),
                None => self.plant.step(&command.v, &command.omega, dt),
            }
        }
    }

    /// The true pose of the target in the camera frame at the last frame.
    pub fn truth(&self) -> nalgebra::Isometry3<f64> {
        self.rendered_at
    }
}

impl FrameSource for Synthetic {
    fn next_frame(&mut self) -> Result<Option<Frame>, SourceError> {
        if self.index >= self.frames {
            return Ok(None);
        }
        let k = self.index;
        self.index += 1;
        self.rendered_at = self.plant.cam_from_target;
        if self.features == Features::Ideal {
            let cam = &self.renderer.camera;
            let pose = self.rendered_at;
            let seen: Option<Vec<nalgebra::Point2<f64>>> = self
                .target_points
                .iter()
                .map(|s| cam.project(&(pose * nalgebra::Point3::from(*s)).coords).map(|p| cam.seen_from_ideal(&p)))
                .collect();
            let ideal = seen.map_or(IdealPoints::Behind, IdealPoints::Seen);
            return Ok(Some(Frame {
                ideal: Some(ideal),
                ..Frame::decoded(k, k as f64 / self.fps, GrayImage::new(0, 0, 0))
            }));
        }
        while let Ok(img) = self.returned.1.try_recv() {
            self.recycle(img);
        }
        let mut img = self.spare.take();
        self.renderer.render_into(&self.rendered_at, &mut img);
        let (image, sensor) = match self.margin_px {
            0 => (img, None),
            m => (img.crop(m, m, self.view.0, self.view.1), Some(Sensor { image: img, margin_px: m })),
        };
        Ok(Some(Frame { sensor, ..Frame::decoded(k, k as f64 / self.fps, image) }))
    }
    fn recycle(&mut self, image: GrayImage) {
        if self.margin_px == 0 {
            self.spare.keep(image);
        }
    }
    fn len_hint(&self) -> Option<u64> {
        Some(self.frames)
    }
    fn describe(&self) -> String {
        format!("synthetic render ({:.1} fps, {} frames)", self.fps, self.frames)
    }
}

//! The live view of `vsplan record`.

use super::VizError;
use nalgebra::Point2;
use rerun::RecordingStream;

use super::blueprint::blueprint_record;
use super::sink::start;
use super::sink::Sink;
use super::style::{corners, scalar, set_time, GREEN};
use super::APP;

/// The live view of `vsplan record`: the frames (as JPEG, at most `image_fps` a second of
/// stream time), the tag's outline where it is found, and a found/not-found series, so that
/// whoever moves the tag along the desired path sees that it is seen.
pub struct RecordView {
    rec: RecordingStream,
    flush_within: Option<std::time::Duration>,
    image_every: f64,
    next_image: f64,
}

impl RecordView {
    /// The final flush waits as long as the sink allows ([`Sink::flush_bound`]).
    pub fn open(sink: &Sink, image_fps: f64) -> Result<Self, VizError> {
        let rec = start(rerun::RecordingStreamBuilder::new(APP).with_blueprint(blueprint_record()), sink)?;
        rec.log_static("record/found", &rerun::SeriesLines::new().with_names(["tag found"]).with_colors([GREEN]))?;
        Ok(Self {
            rec,
            flush_within: sink.flush_bound(),
            image_every: if image_fps > 0.0 { 1.0 / image_fps } else { f64::INFINITY },
            next_image: 0.0,
        })
    }

    pub fn frame(
        &mut self,
        frame: u64,
        t: f64,
        img: &crate::vision::image::GrayImage,
        tag: Option<&[Point2<f64>]>,
    ) -> Result<(), VizError> {
        set_time(&self.rec, frame, t);
        if t + 1e-9 >= self.next_image {
            self.rec.log(
                "record/image",
                &rerun::EncodedImage::from_file_contents(crate::io::image::encode_jpeg(img, 85)?)
                    .with_media_type(rerun::MediaType::JPEG),
            )?;
            self.next_image = if self.next_image + self.image_every > t {
                self.next_image + self.image_every
            } else {
                t + self.image_every
            };
        }
        match tag {
            Some(c) => corners(&self.rec, "record/image/tag", c, GREEN)?,
            None => self.rec.log("record/image/tag", &rerun::Clear::recursive())?,
        }
        scalar(&self.rec, "record/found", tag.is_some() as u8 as f64)
    }

    /// Flushes (bounded for a viewer) and closes the recording.
    pub fn finish(self) -> Result<(), VizError> {
        if let Some(d) = self.flush_within {
            self.rec
                .flush_with_timeout(d)
                .map_err(|e| viz_error!("the viewer did not take the whole recording ({e})"))?;
        } else {
            self.rec.flush_blocking()?;
        }
        Ok(())
    }
}

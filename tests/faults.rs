//! Faults at the edges of the binaries: input that reaches arithmetic,
//! and a standard output that closes early (`| head`).

mod common;

use common::Bin;
use std::io::Read;
use std::time::{Duration, Instant};

#[test]
fn board_sizes_that_overflow_are_bad_input_not_a_hang() {
    let out = common::out_dir().join("board-overflow.json");
    for args in [
        vec!["65536x65536", "--tag-size", "0.1"],
        vec!["4294967295x2", "--tag-size", "0.1"],
        vec!["2x2", "--tag-size", "0.1", "--first-id", "4294967295"],
    ] {
        let t0 = Instant::now();
        let err = Bin::vsplan().arg("board").args(&args).arg("-o").arg(&out).exits(2).stderr;
        assert!(err.lines().count() == 1 && !err.contains("panicked"), "{args:?}: {err}");
        assert!(t0.elapsed() < Duration::from_secs(5), "{args:?} took {:?}", t0.elapsed());
    }
}

/// A reader that takes one byte and goes away, as `| head -c 1` does.
fn closed_early(c: Bin) -> (Option<i32>, String) {
    let mut child = c.spawn();
    let mut one = [0u8; 1];
    let _ = child.stdout.take().unwrap().read(&mut one);
    // The pipe is closed here (its reading end dropped).
    let mut err = String::new();
    child.stderr.take().unwrap().read_to_string(&mut err).unwrap();
    (child.wait().unwrap().code(), err)
}

#[test]
fn the_tools_survive_a_standard_output_closed_early() {
    // Real pixels from the repository itself (the bundled desired images), so that the test
    // needs nothing beside it.
    let mut images: Vec<_> = std::fs::read_dir(common::dataset().join("desired"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "png"))
        .collect();
    images.sort();
    images.truncate(40);
    assert!(!images.is_empty());
    // Many lines: the images several times over.
    let mut c = Bin::vsbench().arg("corners");
    for _ in 0..4 {
        c = c.args(&images);
    }
    let (code, err) = closed_early(c);
    assert_eq!(code, Some(0), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    let c = Bin::vsplan()
        .arg("fit")
        .arg(common::dataset().join("desired"))
        .arg("-o")
        .arg(common::out_dir().join("closed-early.json"));
    let (code, err) = closed_early(c);
    assert!(matches!(code, Some(0)), "{code:?}: {err}");
    assert!(!err.contains("panicked"), "{err}");
}

/// A frame source whose code panics at its fourth frame (a bug in a source, on the decoder's
/// thread): the run must end with the panic's message, never as if the video had ended, and
/// never wait forever (the newest-frame feed waits on a condition variable).
struct PanicsAtFrame3 {
    k: u64,
    size: (u32, u32),
}

impl vservo::io::source::FrameSource for PanicsAtFrame3 {
    fn next_frame(&mut self) -> Result<Option<vservo::io::source::Frame>, vservo::io::source::SourceError> {
        if self.k == 3 {
            panic!("the test source's bug at frame 3");
        }
        self.k += 1;
        std::thread::sleep(Duration::from_millis(10));
        let img = vservo::vision::image::GrayImage::new(self.size.0, self.size.1, 128);
        Ok(Some(vservo::io::source::Frame::decoded(self.k - 1, self.k as f64 / 30.0, img)))
    }
    fn describe(&self) -> String {
        "a source that panics".into()
    }
}

/// A pipeline on the bundled plan over the source `source` makes for the plan camera's image
/// size, run on a thread of its own with `outputs`: its result (frames, or the error's words),
/// or None when it does not end within 20 s.
fn run_pipeline(
    source: impl FnOnce((u32, u32)) -> Box<dyn vservo::io::source::FrameSource + Send>,
    feed: vservo::run::pipeline::Feed,
    outputs: impl FnOnce(&vservo::run::pipeline::Input) -> vservo::run::pipeline::Outputs + Send + 'static,
) -> Option<Result<u64, String>> {
    use vservo::run::pipeline::{Decoder, Input, Pipeline};
    let plan = vservo::io::plan::Plan::load(common::fit_plan()).unwrap();
    let source = source((plan.camera.width_px, plan.camera.height_px));
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let det = vservo::vision::detect::TagDetector::new(vservo::vision::detect::DetectorConfig {
            family: plan.tag.family,
            tag_id: plan.tag.id,
            camera: Some(plan.camera),
            ..Default::default()
        })
        .unwrap();
        let settings =
            vservo::run::settings::RunSettings::for_plan(&plan, vservo::core::control::Configuration::FixedCamera);
        let mut p = Pipeline {
            tracker: vservo::vision::track::Tracker::new(det, Default::default()),
            runner: vservo::run::step::Runner::new(plan.clone(), settings),
            scenario: None,
            duration_secs: f64::INFINITY,
            remote: None,
        };
        let input = Input::Decoded(Decoder::spawn(source, feed));
        let outputs = outputs(&input);
        let stop = std::sync::atomic::AtomicBool::new(false);
        let _ = tx.send(p.run(input, outputs, &stop, |_| {}).map(|s| s.frames).map_err(|e| e.to_string()));
    });
    rx.recv_timeout(Duration::from_secs(20)).ok()
}

#[test]
fn a_decoder_thread_that_panics_ends_the_run_with_its_message() {
    use vservo::run::pipeline::{Feed, Outputs};
    for feed in [Feed::Queue, Feed::Latest] {
        let r = run_pipeline(|size| Box::new(PanicsAtFrame3 { k: 0, size }), feed, |_| Outputs::default())
            .unwrap_or_else(|| panic!("{feed:?}: the run hangs"));
        let e = r.expect_err("a panicked source is not the end of a video");
        assert!(e.contains("panicked") && e.contains("the test source's bug at frame 3"), "{feed:?}: {e}");
    }
}

/// Frames of the camera's size, blank (the tag lost: commands are zero, records still go out).
struct Blank {
    k: u64,
    size: (u32, u32),
}

impl vservo::io::source::FrameSource for Blank {
    fn next_frame(&mut self) -> Result<Option<vservo::io::source::Frame>, vservo::io::source::SourceError> {
        self.k += 1;
        std::thread::sleep(Duration::from_millis(5));
        let img = vservo::vision::image::GrayImage::new(self.size.0, self.size.1, 128);
        Ok((self.k < 10_000).then(|| vservo::io::source::Frame::decoded(self.k - 1, self.k as f64 / 30.0, img)))
    }
    fn describe(&self) -> String {
        "blank frames".into()
    }
}

/// A writer whose code panics at its fifth write (a bug under the JSON-lines sink).
struct PanicsAtWrite5(u32);

impl std::io::Write for PanicsAtWrite5 {
    fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
        self.0 += 1;
        assert!(self.0 < 5, "the test writer's bug at write 5");
        Ok(b.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

/// A logger whose code panics at its fifth frame (a bug in the Rerun logger).
struct PanicsAtLog5(u32);

impl vservo::run::pipeline::FrameLogger for PanicsAtLog5 {
    fn log(&mut self, _: &vservo::run::pipeline::VizFrame) -> Result<(), vservo::run::pipeline::LogError> {
        self.0 += 1;
        assert!(self.0 < 5, "the test logger's bug at frame 5");
        Ok(())
    }
    fn finish(self: Box<Self>) -> Result<(), vservo::run::pipeline::LogError> {
        Ok(())
    }
}

#[test]
fn a_sink_thread_that_panics_ends_the_run_with_its_message() {
    use vservo::run::pipeline::{Feed, JsonlSink, Outputs, VizSink};
    let blank = |size| -> Box<dyn vservo::io::source::FrameSource + Send> { Box::new(Blank { k: 0, size }) };
    let r = run_pipeline(blank, Feed::Queue, |_| Outputs {
        jsonl: Some(JsonlSink::spawn(Box::new(PanicsAtWrite5(0)), true)),
        ..Default::default()
    })
    .expect("the run hangs");
    let e = r.expect_err("commands that stopped reaching their reader end the run");
    assert!(e.contains("JSON-lines writer's thread panicked") && e.contains("bug at write 5"), "{e}");
    let r = run_pipeline(blank, Feed::Queue, |input| Outputs {
        viz: Some(VizSink::spawn(Box::new(PanicsAtLog5(0)), input.recycler(), None, "the test logger")),
        log_fps: f64::INFINITY,
        ..Default::default()
    })
    .expect("the run hangs");
    let e = r.expect_err("a logger that died ends the run");
    assert!(e.contains("Rerun logger's thread panicked") && e.contains("bug at frame 5"), "{e}");
}

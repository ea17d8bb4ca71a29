//! Faults at the edges of the binaries (issue 27, item 4): input that reaches arithmetic,
//! and a standard output that closes early (`| head`).

mod common;

use std::io::Read;
use std::process::{Command, Stdio};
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
        let o =
            Command::new(env!("CARGO_BIN_EXE_vsplan")).arg("board").args(&args).arg("-o").arg(&out).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.lines().count() == 1 && !err.contains("panicked"), "{args:?}: {err}");
        assert!(t0.elapsed() < Duration::from_secs(5), "{args:?} took {:?}", t0.elapsed());
    }
}

/// A reader that takes one byte and goes away, as `| head -c 1` does.
fn closed_early(mut c: Command) -> (Option<i32>, String) {
    let mut child = c.stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap();
    let mut one = [0u8; 1];
    let _ = child.stdout.take().unwrap().read(&mut one);
    // The pipe is closed here (its reading end dropped).
    let mut err = String::new();
    child.stderr.take().unwrap().read_to_string(&mut err).unwrap();
    (child.wait().unwrap().code(), err)
}

#[test]
fn the_tools_survive_a_standard_output_closed_early() {
    let photos = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/photos");
    let mut images: Vec<_> = std::fs::read_dir(&photos)
        .unwrap_or_else(|e| panic!("{}: {e} (AprilTag's test photographs, in ../shared)", photos.display()))
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "jpg"))
        .collect();
    images.sort();
    assert!(!images.is_empty());
    // Many lines: the photographs several times over.
    let mut c = Command::new(env!("CARGO_BIN_EXE_vsbench"));
    c.arg("corners");
    for _ in 0..4 {
        c.args(&images);
    }
    let (code, err) = closed_early(c);
    assert_eq!(code, Some(0), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    let mut c = Command::new(env!("CARGO_BIN_EXE_vsplan"));
    c.arg("fit").arg(common::dataset().join("desired")).arg("-o").arg(common::out_dir().join("closed-early.json"));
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

#[test]
fn a_decoder_thread_that_panics_ends_the_run_with_its_message() {
    use vservo::core::control::Configuration;
    use vservo::run::pipeline::{Decoder, Feed, Input, Outputs, Pipeline};
    let plan = vservo::io::plan::Plan::load(common::fit_plan()).unwrap();
    for feed in [Feed::Queue, Feed::Latest] {
        let (tx, rx) = std::sync::mpsc::channel();
        let plan = plan.clone();
        std::thread::spawn(move || {
            let det = vservo::vision::detect::TagDetector::new(vservo::vision::detect::DetectorConfig {
                family: plan.tag.family,
                tag_id: plan.tag.id,
                camera: Some(plan.camera),
                ..Default::default()
            })
            .unwrap();
            let settings = vservo::run::settings::RunSettings::for_plan(&plan, Configuration::FixedCamera);
            let mut p = Pipeline {
                tracker: vservo::vision::track::Tracker::new(det, Default::default()),
                runner: vservo::run::step::Runner::new(plan.clone(), settings),
                scenario: None,
                duration_secs: f64::INFINITY,
                remote: None,
            };
            let src = PanicsAtFrame3 { k: 0, size: (plan.camera.width_px, plan.camera.height_px) };
            let input = Input::Decoded(Decoder::spawn(Box::new(src), feed));
            let stop = std::sync::atomic::AtomicBool::new(false);
            let _ =
                tx.send(p.run(input, Outputs::default(), &stop, |_| {}).map(|s| s.frames).map_err(|e| e.to_string()));
        });
        let r = rx.recv_timeout(Duration::from_secs(20)).unwrap_or_else(|_| panic!("{feed:?}: the run hangs"));
        let e = r.expect_err("a panicked source is not the end of a video");
        assert!(e.contains("panicked") && e.contains("the test source's bug at frame 3"), "{feed:?}: {e}");
    }
}

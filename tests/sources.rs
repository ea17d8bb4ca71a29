//! Frame sources on small generated inputs: a folder with mixed formats in natural order,
//! times from --fps and from a timestamps file; .mp4 (H.264) and .avi (MJPG) written and
//! read back with the container's times; bad inputs give clear errors, never panics.
#![cfg(all(feature = "vision", feature = "viz", feature = "cli"))]

use std::path::{Path, PathBuf};
use vservo::io::image;
use vservo::io::source::{FrameSource, ImageFolder, SourceError, Timing, VideoFile};
use vservo::io::video_writer::VideoSink;
use vservo::vision::image::GrayImage;

fn tmpdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("vservo-test-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A frame whose brightness encodes k, with a gradient so codecs have something to do.
fn frame(k: u32, w: u32, h: u32) -> GrayImage {
    let mut img = GrayImage::new(w, h, 0);
    for r in 0..h {
        for c in 0..w {
            img.pixels[(r * w + c) as usize] = (20 + 20 * k + (c / 16)).min(255) as u8;
        }
    }
    img
}

fn mean(img: &GrayImage) -> f64 {
    img.pixels.iter().map(|&p| p as f64).sum::<f64>() / img.pixels.len() as f64
}

#[test]
fn folder_mixed_formats_natural_order_and_times() {
    let d = tmpdir("folder");
    let names = ["img1.png", "img2.pgm", "img10.bmp", "img3.tiff", "img4.jpg"];
    for (name, k) in names.iter().zip([0u32, 1, 4, 2, 3]) {
        image::write_gray(&d.join(name), &frame(k, 64, 48)).unwrap();
    }
    std::fs::write(d.join("notes.txt"), "not an image").unwrap();
    let mut f = ImageFolder::open(&d, &Timing::Fps(10.0)).unwrap();
    assert_eq!(f.len_hint(), Some(5));
    let mut labels = vec![];
    let mut k = 0;
    while let Some(fr) = f.next_frame().unwrap() {
        assert_eq!(fr.index, k as u64);
        assert!((fr.time_secs - k as f64 / 10.0).abs() < 1e-12);
        let want = mean(&frame([0, 1, 2, 3, 4][k], 64, 48));
        assert!((mean(&fr.image) - want).abs() < 2.0, "{}: brightness {} want {want}", fr.label, mean(&fr.image));
        labels.push(fr.label);
        k += 1;
    }
    assert_eq!(labels, ["img1.png", "img2.pgm", "img3.tiff", "img4.jpg", "img10.bmp"]);

    // Times from a file, by name.
    let ts = d.join("times.txt");
    std::fs::write(&ts, "# name time\nimg1.png 0.0\nimg2.pgm 0.5\nimg3.tiff 0.75\nimg4.jpg 1.0\nimg10.bmp 2.0\n")
        .unwrap();
    let mut f = ImageFolder::open(&d, &Timing::File(ts.clone())).unwrap();
    let mut times = vec![];
    while let Some(fr) = f.next_frame().unwrap() {
        times.push(fr.time_secs);
    }
    assert_eq!(times, [0.0, 0.5, 0.75, 1.0, 2.0]);
    // Non-increasing times are an error naming the line.
    std::fs::write(&ts, "0\n1\n1\n2\n3\n").unwrap();
    let e = ImageFolder::open(&d, &Timing::File(ts)).err().unwrap();
    assert!(e.to_string().contains("line 3"), "{e}");
}

#[test]
fn bad_folders_are_clear_errors() {
    let d = tmpdir("empty");
    assert!(matches!(ImageFolder::open(&d, &Timing::Fps(30.0)), Err(SourceError::EmptyFolder(_))));
    assert!(matches!(ImageFolder::open(Path::new("/no/such/dir"), &Timing::Fps(30.0)), Err(SourceError::Missing(_))));
    assert!(matches!(
        ImageFolder::open(&d, &Timing::Fps(0.0)),
        Err(SourceError::EmptyFolder(_)) | Err(SourceError::BadFps(_))
    ));

    // A corrupt file with an image extension.
    let d = tmpdir("corrupt");
    image::write_gray(&d.join("a1.png"), &frame(0, 32, 32)).unwrap();
    std::fs::write(d.join("a2.png"), b"definitely not a PNG").unwrap();
    let mut f = ImageFolder::open(&d, &Timing::Fps(30.0)).unwrap();
    assert!(f.next_frame().unwrap().is_some());
    // One bad frame: the stream goes on after it.
    let e = f.next_frame().err().unwrap();
    assert!(matches!(e, SourceError::BadFrame { index: 1, .. }) && e.is_bad_frame(), "{e}");
    assert!(e.to_string().contains("a2.png") && e.to_string().contains("not a readable image"), "{e}");
    assert!(f.next_frame().unwrap().is_none(), "the end after the bad frame");

    // Images of different sizes.
    let d = tmpdir("sizes");
    image::write_gray(&d.join("a1.png"), &frame(0, 32, 32)).unwrap();
    image::write_gray(&d.join("a2.png"), &frame(0, 40, 32)).unwrap();
    let mut f = ImageFolder::open(&d, &Timing::Fps(30.0)).unwrap();
    f.next_frame().unwrap();
    let e = f.next_frame().err().unwrap();
    assert!(matches!(e, SourceError::BadFrame { .. }), "{e}");
    assert!(e.to_string().contains("40×32"), "{e}");

    // Not a video.
    let bad = d.join("x.mp4");
    std::fs::write(&bad, b"nope").unwrap();
    assert!(VideoFile::open(&bad).is_err());
    assert!(VideoFile::open(Path::new("/no/such.mp4")).is_err());
}

#[test]
fn videos_written_and_read_back() {
    let d = tmpdir("video");
    for ext in ["mp4", "avi"] {
        let p = d.join(format!("clip.{ext}"));
        let mut w = VideoSink::create(&p, 25.0, 160, 120).unwrap();
        for k in 0..10 {
            w.write(&frame(k, 160, 120)).unwrap();
        }
        w.finish().unwrap();
        let mut v = VideoFile::open(&p).unwrap();
        assert!((v.fps() - 25.0).abs() < 0.01, "{ext}: fps {}", v.fps());
        let mut k = 0u32;
        while let Some(fr) = v.next_frame().unwrap() {
            assert_eq!((fr.image.width, fr.image.height), (160, 120));
            assert!((fr.time_secs - k as f64 / 25.0).abs() < 1e-3, "{ext}: frame {k} at {} s", fr.time_secs);
            let want = mean(&frame(k, 160, 120));
            assert!(
                (mean(&fr.image) - want).abs() < 3.0,
                "{ext}: frame {k} brightness {} want {want}",
                mean(&fr.image)
            );
            k += 1;
        }
        assert_eq!(k, 10, "{ext}: frame count");
    }
}

/// The decoder thread: a file source delivers every frame in order through its queue of
/// two; a live feed keeps only the newest frame, dropping (and counting) the ones a slow
/// consumer did not take, never queueing them. Buffers handed back are reused.
#[test]
fn decoder_thread_queues_files_and_keeps_only_the_newest_live_frame() {
    use vservo::run::pipeline::{Decoder, Feed};
    let dir = tmpdir("decoder");
    for k in 0..40 {
        // Frames of a camera's size: decoding them takes longer than the consumer's first take.
        image::write_gray(&dir.join(format!("f{k:02}.png")), &frame(k % 10, 640, 480)).unwrap();
    }
    let mut d = Decoder::spawn(Box::new(ImageFolder::open(&dir, &Timing::Fps(30.0)).unwrap()), Feed::Queue);
    let recycle = d.recycler();
    let mut seen = vec![];
    while let Some(f) = d.next() {
        let f = f.unwrap();
        seen.push(f.index);
        let _ = recycle.send(f.image); // (fails only once the decoder has ended)
    }
    assert_eq!(seen, (0..40).collect::<Vec<u64>>(), "a file source loses nothing");
    assert_eq!(d.dropped(), 0);
    d.finish();

    let mut d = Decoder::spawn(Box::new(ImageFolder::open(&dir, &Timing::Fps(30.0)).unwrap()), Feed::Latest);
    let mut seen = vec![];
    while let Some(f) = d.next() {
        seen.push(f.unwrap().index);
        // The first wait long enough for the decoder to run ahead on a loaded machine too.
        std::thread::sleep(std::time::Duration::from_millis(if seen.len() == 1 { 300 } else { 15 }));
    }
    let dropped = d.dropped();
    d.finish();
    assert!(seen.len() >= 2 && seen.windows(2).all(|w| w[0] < w[1]), "newest first, in order: {seen:?}");
    assert!(
        dropped > 0 && seen.len() < 40,
        "a slow consumer sees fewer frames: {} seen, {dropped} dropped",
        seen.len()
    );
    assert_eq!(seen.len() as u64 + dropped, 40, "every frame is either delivered or counted as dropped");
}

//! A video file in the recording without the whole file in memory: a stream without B-frames
//! goes to Rerun as a `VideoStream`, each frame carrying its own sample (H.264 and H.265 in
//! Annex B, a keyframe with its parameter sets); one with B-frames (which the viewer's stream
//! cannot take) stays a video asset while small, and goes as images when large. Checked on clips
//! ffmpeg encodes, with the real `rerun rrd verify` and `rerun rrd print`.
#![cfg(all(feature = "vision", feature = "viz", feature = "cli"))]

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use vservo::io::source::{FrameSource, StreamCodec, VideoFile};

fn encode(name: &str, args: &[&str]) -> Option<PathBuf> {
    let out = common::out_dir().join(name);
    let o = Command::new("ffmpeg")
        .args(["-v", "error", "-y", "-i"])
        .arg(common::dataset().join("current.mp4"))
        .args(args)
        .arg(&out)
        .output()
        .expect("ffmpeg");
    o.status.success().then_some(out)
}

/// The NAL unit types of an Annex B sample (start codes of 3 or 4 bytes).
fn nal_types(b: &[u8], hevc: bool) -> Vec<u8> {
    let mut out = vec![];
    let mut i = 0;
    while i + 3 < b.len() {
        if b[i] == 0 && b[i + 1] == 0 && b[i + 2] == 1 {
            let h = b[i + 3];
            out.push(if hevc { (h >> 1) & 0x3F } else { h & 0x1F });
            i += 3;
        }
        i += 1;
    }
    out
}

/// Every frame of `path` carries its sample; keyframes hold the parameter sets.
fn samples_of(path: &Path, codec: StreamCodec) -> (usize, usize) {
    let mut v = VideoFile::open(path).unwrap();
    assert_eq!(v.video_stream().map(|(c, _)| c), Some(codec), "{}", path.display());
    assert!(v.video_asset().is_none(), "a stream is not also an asset");
    let hevc = codec == StreamCodec::H265;
    let (mut frames, mut keys) = (0, 0);
    while let Some(f) = v.next_frame().unwrap() {
        let s = f.sample.as_ref().unwrap_or_else(|| panic!("frame {} has no sample", f.index));
        assert!(s.bytes.starts_with(&[0, 0, 0, 1]) || s.bytes.starts_with(&[0, 0, 1]), "Annex B: {:?}", &s.bytes[..8]);
        let types = nal_types(&s.bytes, hevc);
        if s.keyframe {
            keys += 1;
            // SPS and PPS (H.264 7, 8; H.265 VPS 32, SPS 33, PPS 34) before the picture.
            let want: &[u8] = if hevc { &[32, 33, 34] } else { &[7, 8] };
            assert!(want.iter().all(|t| types.contains(t)), "keyframe {}: NAL types {types:?}", f.index);
        }
        frames += 1;
        v.recycle(f.image);
    }
    (frames, keys)
}

fn vsrun_save(video: &Path, rrd: &Path) -> String {
    common::Bin::vsrun().plan(common::fit_plan()).arg("--video").arg(video).save(rrd).ok().stderr
}

#[test]
fn a_clip_without_b_frames_is_recorded_as_a_video_stream_a_sample_per_frame() {
    let h264 = encode("stream-h264.mp4", &["-c:v", "libx264", "-bf", "0", "-g", "60", "-pix_fmt", "yuv420p"]).unwrap();
    let (frames, keys) = samples_of(&h264, StreamCodec::H264);
    assert_eq!(frames, 601);
    assert!(keys >= 10, "a keyframe every 60 frames: {keys}");
    let rrd = common::out_dir().join("stream-h264.rrd");
    let err = vsrun_save(&h264, &rrd);
    assert!(err.contains("601 frames, 0 lost"), "{err}");
    let rows = common::rrd_rows(&rrd);
    assert_eq!(rows("/world/camera/image", "VideoStream:codec"), 1, "the codec, once");
    assert_eq!(rows("/world/camera/image", "VideoStream:sample"), 601, "a sample per frame");
    assert_eq!(rows("/world/camera/image", "VideoStream:is_keyframe"), 601);
    assert_eq!(rows("/world/camera/image", "AssetVideo"), 0, "no asset");
    assert_eq!(rows("/world/camera/image", "EncodedImage"), 0, "no images");
    // The samples are the video: the recording is about as large as the file, not a JPEG a frame.
    let (video, recording) = (std::fs::metadata(&h264).unwrap().len(), std::fs::metadata(&rrd).unwrap().len());
    assert!(recording < video + (2 << 20), "recording {recording} bytes for a video of {video}");
    // H.265 too, where this FFmpeg has an encoder for it.
    if let Some(hevc) = encode("stream-h265.mp4", &["-c:v", "libx265", "-x265-params", "bframes=0:log-level=error"]) {
        let (frames, keys) = samples_of(&hevc, StreamCodec::H265);
        assert_eq!(frames, 601);
        assert!(keys >= 1);
    }
}

#[test]
fn a_clip_with_b_frames_is_an_asset_while_small_and_images_when_large() {
    // The bundled clip has B-frames (the viewer's stream cannot take them): the asset.
    let small = common::dataset().join("current.mp4");
    let v = VideoFile::open(&small).unwrap();
    assert!(v.video_stream().is_none() && v.video_asset().is_some());
    // Larger than the asset's bound: neither; its frames go to the recording as images.
    // (A little noise, fine quantisation: some 19 MB; lossless coding would have no B-frames.)
    let args = ["-vf", "noise=alls=2:allf=t", "-c:v", "libx264", "-preset", "ultrafast", "-bf", "2", "-qp", "10"];
    let large = encode("bframes-large.mp4", &[&args[..], &["-pix_fmt", "yuv420p"]].concat()).unwrap();
    let size = std::fs::metadata(&large).unwrap().len();
    assert!(size > vservo::io::source::VIDEO_ASSET_MAX_BYTES, "{size} bytes");
    let v = VideoFile::open(&large).unwrap();
    assert!(v.video_stream().is_none() && v.video_asset().is_none());
    let rrd = common::out_dir().join("bframes-large.rrd");
    vsrun_save(&large, &rrd);
    let rows = common::rrd_rows(&rrd);
    assert!(rows("/world/camera/image", "EncodedImage:blob") > 0, "frames as images");
    assert_eq!(rows("/world/camera/image", "AssetVideo") + rows("/world/camera/image", "VideoStream"), 0);
}

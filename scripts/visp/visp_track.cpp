// A ViSP user's tracking loop, as a speed baseline for vsrun (scripts/visp_bench.sh):
// ViSP's own video reader (vpVideoReader; in Debian's ViSP 3.5 it reads through OpenCV's
// VideoCapture and converts each frame to gray with vpImageConvert) decodes the clip, and
// vpDetectorAprilTag (tag36h11, quad_decimate 2, ViSP's default thread count unless
// --threads is given, no pose) searches every whole frame.
//
// Usage: visp_track CLIP.mp4 [--threads N] [--decode-only]
// Prints one JSON object: {"frames", "seconds", "fps", "detected", "decode_seconds",
// "detect_seconds", "threads"} — seconds from opening the clip to the last frame searched;
// detected = frames with at least one tag36h11 found.
#include <visp3/core/vpImage.h>
#include <visp3/detection/vpDetectorAprilTag.h>
#include <visp3/io/vpVideoReader.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>

namespace {

using Clock = std::chrono::steady_clock;

double since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

int usage()
{
  std::fprintf(stderr, "usage: visp_track CLIP.mp4 [--threads N] [--decode-only]\n");
  return 2;
}

} // namespace

int main(int argc, char **argv)
{
  if (argc < 2) {
    return usage();
  }
  const std::string clip = argv[1];
  int threads = 0; // 0: leave ViSP's default
  bool decode_only = false;
  for (int i = 2; i < argc; i++) {
    if (std::strcmp(argv[i], "--threads") == 0 && i + 1 < argc) {
      threads = std::atoi(argv[++i]);
    } else if (std::strcmp(argv[i], "--decode-only") == 0) {
      decode_only = true;
    } else {
      return usage();
    }
  }

  try {
    vpDetectorAprilTag detector(vpDetectorAprilTag::TAG_36h11);
    detector.setAprilTagQuadDecimate(2.0f);
    if (threads > 0) {
      detector.setAprilTagNbThreads(threads);
    }

    vpImage<unsigned char> gray;
    vpVideoReader reader;
    const Clock::time_point start = Clock::now();
    reader.setFileName(clip);
    // open() reads a frame and goes back to the start: the loop below, the one of ViSP's own
    // video tutorials, then acquires every frame of the clip once.
    reader.open(gray);
    long frames = 0, detected = 0;
    double decode_s = 0.0, detect_s = 0.0;
    while (!reader.end()) {
      const Clock::time_point t0 = Clock::now();
      reader.acquire(gray);
      decode_s += since(t0);
      frames++;
      if (!decode_only) {
        const Clock::time_point t1 = Clock::now();
        if (detector.detect(gray) && detector.getNbObjects() > 0) {
          detected++;
        }
        detect_s += since(t1);
      }
    }
    const double seconds = since(start);
    std::printf("{\"frames\": %ld, \"seconds\": %.6f, \"fps\": %.3f, \"detected\": %ld, \"decode_seconds\": %.6f, "
                "\"detect_seconds\": %.6f, \"threads\": %s, \"decode_only\": %s}\n",
                frames, seconds, frames / seconds, detected, decode_s, detect_s,
                threads > 0 ? std::to_string(threads).c_str() : "\"default\"", decode_only ? "true" : "false");
  } catch (const vpException &e) {
    std::fprintf(stderr, "visp_track: %s\n", e.getMessage());
    return 1;
  }
  return 0;
}

//! Debian splits libapriltag: `image_u8_*` (used by the apriltag crate to wrap
//! pixel buffers) lives in libapriltag-utils, which apriltag-sys does not link.
fn main() {
    if std::env::var_os("CARGO_FEATURE_VISION").is_some() {
        println!("cargo:rustc-link-lib=dylib=apriltag-utils");
    }
    println!("cargo:rerun-if-changed=build.rs");
}

//! Free space on the filesystem a file is written to: what lets a recording be closed whole
//! before the disk fills (a file cut mid-write does not verify).

use std::path::Path;

/// Bytes free to an unprivileged writer on the filesystem that holds `path` (or, for a file
/// not yet there, its folder); `None` when it cannot be told.
pub fn free_bytes(path: &Path) -> Option<u64> {
    let dir = if path.is_dir() {
        path
    } else {
        path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."))
    };
    let c = std::ffi::CString::new(dir.as_os_str().as_encoded_bytes()).ok()?;
    // SAFETY: a zeroed statvfs is a valid out-parameter.
    let mut s: libc::statvfs = unsafe { std::mem::zeroed() };
    // SAFETY: `c` is a valid C string and `s` a writable statvfs.
    (unsafe { libc::statvfs(c.as_ptr(), &mut s) } == 0).then(|| s.f_bavail as u64 * s.f_frsize as u64)
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_temporary_folder_has_some_room_and_a_missing_folder_none() {
        assert!(super::free_bytes(&std::env::temp_dir().join("not-yet.rrd")).is_some_and(|b| b > 0));
        assert_eq!(super::free_bytes(std::path::Path::new("/no/such/folder/x.rrd")), None);
    }
}

//! Reading input files defensively: only regular files (not devices, FIFOs or directories,
//! which would hang or never end) and only up to a size that fits what they hold.

use std::io::Read;
use std::path::Path;

/// Largest map, layout or overlay file read (a 4096 × 4096 map is 16 MiB).
pub const MAX_MAP_BYTES: u64 = 64 << 20;

/// Reads `path` whole if it is a regular file of at most `limit` bytes; `what` names the kind
/// of file in errors (e.g. "map file"); callers add the path.
pub fn read_limited(path: &Path, limit: u64, what: &str) -> std::io::Result<Vec<u8>> {
    let err = |kind, m: String| std::io::Error::new(kind, m);
    let meta = std::fs::metadata(path)?;
    if !meta.is_file() {
        return Err(err(std::io::ErrorKind::InvalidInput, "not a regular file (a device, pipe or folder)".into()));
    }
    if meta.len() > limit {
        return Err(err(
            std::io::ErrorKind::InvalidInput,
            format!("{} bytes, more than the {limit} a {what} may have", meta.len()),
        ));
    }
    let mut bytes = Vec::with_capacity(meta.len() as usize);
    // `take` also bounds a file that grows while it is read.
    std::fs::File::open(path)?.take(limit + 1).read_to_end(&mut bytes)?;
    if bytes.len() as u64 > limit {
        return Err(err(std::io::ErrorKind::InvalidInput, format!("grew past the {limit} bytes a {what} may have")));
    }
    Ok(bytes)
}

/// [`read_limited`] as UTF-8 text (a leading byte-order mark is dropped).
pub fn read_text_limited(path: &Path, limit: u64, what: &str) -> std::io::Result<String> {
    let bytes = read_limited(path, limit, what)?;
    let text = String::from_utf8(bytes).map_err(|e| {
        std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!("not UTF-8 text (byte {} is not)", e.utf8_error().valid_up_to()),
        )
    })?;
    Ok(text.strip_prefix('\u{feff}').map(str::to_string).unwrap_or(text))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn devices_directories_and_large_files_are_refused() {
        for p in ["/dev/zero", "/dev/null", "/"] {
            let e = read_limited(Path::new(p), 1 << 20, "map file").unwrap_err().to_string();
            assert!(e.contains("not a regular file"), "{p}: {e}");
        }
        let f = std::env::temp_dir().join(format!("esrl-files-{}", std::process::id()));
        std::fs::write(&f, b"\xef\xbb\xbfdim: 1 1\n").unwrap();
        assert_eq!(read_text_limited(&f, 100, "map file").unwrap(), "dim: 1 1\n");
        let e = read_limited(&f, 4, "map file").unwrap_err().to_string();
        assert!(e.contains("more than the 4"), "{e}");
        std::fs::write(&f, b"\xff\xfe").unwrap();
        assert!(read_text_limited(&f, 100, "map file").unwrap_err().to_string().contains("not UTF-8"));
        std::fs::remove_file(&f).unwrap();
    }
}

//! Bounded reads of model files: `pucl inspect` and `pucl sign` never read more than a `.pucl` file
//! can be.

use std::io::Read;
use std::path::Path;

/// The largest file `pucl inspect` (and `pucl sign`) reads: 1 MiB. The largest model the format allows
/// (8 f32 layers of 64 × 64, 255 state names of 64 bytes) is about 150 KiB.
pub const MAX_INSPECT_BYTES: u64 = 1 << 20;

/// Why [`read_limited`] read nothing.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    /// The file cannot be read.
    #[error("cannot read '{path}': {source}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
    /// The file is larger than any `.pucl` file can be.
    #[error("'{path}' is {len} bytes, over the {MAX_INSPECT_BYTES}-byte limit for a .pucl file: not read")]
    TooLarge {
        /// The file.
        path: String,
        /// Its length.
        len: u64,
    },
}

/// Reads `path` if it is at most [`MAX_INSPECT_BYTES`] long; otherwise a one-line error.
pub fn read_limited(path: &Path) -> Result<Vec<u8>, ReadError> {
    let cannot = |source: std::io::Error| ReadError::Io {
        path: path.display().to_string(),
        source,
    };
    let f = std::fs::File::open(path).map_err(cannot)?;
    let too_big = |len: u64| ReadError::TooLarge {
        path: path.display().to_string(),
        len,
    };
    let len = f.metadata().map_err(cannot)?.len();
    if len > MAX_INSPECT_BYTES {
        return Err(too_big(len));
    }
    let mut bytes = Vec::new();
    f.take(MAX_INSPECT_BYTES + 1)
        .read_to_end(&mut bytes)
        .map_err(cannot)?;
    if bytes.len() as u64 > MAX_INSPECT_BYTES {
        return Err(too_big(bytes.len() as u64)); // grew while being read
    }
    Ok(bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    const CIRCLE: &[u8] = include_bytes!("../../core/tests/data/circle-handmade.pucl");

    #[test]
    fn large_files_are_refused_unread() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("big.pucl");
        let f = std::fs::File::create(&p).unwrap();
        f.set_len(MAX_INSPECT_BYTES + 1).unwrap();
        let e = read_limited(&p).unwrap_err().to_string();
        assert!(
            e.contains("over the 1048576-byte limit") && !e.contains('\n'),
            "{e}"
        );
        std::fs::write(&p, CIRCLE).unwrap();
        assert_eq!(read_limited(&p).unwrap(), CIRCLE);
    }
}

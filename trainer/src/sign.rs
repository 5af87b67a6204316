//! `pucl keygen` and `pucl sign`: Ed25519 keys and signed `.pucl` files (the container is specified in
//! `core/FORMAT.md`, "Signed files"; `pucl-core` verifies it with `ConstraintModel::from_signed_bytes`).
//!
//! Key files are text:
//! ```text
//! pucl-ed25519-secret-key v1        (KEY, mode 0600)      pucl-ed25519-public-key v1   (KEY.pub)
//! <64 hex digits: the 32-byte seed>                       <64 hex digits: the public key>
//! ```
//!
//! The secret seed is drawn from the operating system's random source (`getrandom`). This is the one
//! place in the project where no seed is taken from the configuration: a key derived from a
//! reproducible seed would be a key anyone with the config could recompute.

use std::path::{Path, PathBuf};

use ed25519_dalek::{Signer, SigningKey};
use pucl_core::signed::{self, PUBLIC_KEY_LEN};
use pucl_core::{ConstraintModel, ModelError};

use crate::atomic::{write_atomic, write_atomic_mode, WriteError};
use crate::read::ReadError;

/// Why a key or a signature could not be made or read (one line, naming the file).
#[derive(Debug, thiserror::Error)]
pub enum SignError {
    /// `pucl keygen` does not overwrite a key.
    #[error("'{0}' exists: not overwriting a key")]
    KeyExists(String),
    /// The operating system gave no randomness.
    #[error("no randomness from the operating system: {0}")]
    NoRandomness(getrandom::Error),
    /// A key file cannot be read.
    #[error("cannot read '{path}': {source}")]
    ReadKey {
        /// The file.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
    /// A file is not a key file of the expected kind.
    #[error("'{path}' is not a pucl key file ({reason})")]
    NotAKeyFile {
        /// The file.
        path: String,
        /// What is wrong.
        reason: String,
    },
    /// The key line is not 64 hex digits.
    #[error("'{0}': the key is not 64 hex digits")]
    BadKey(String),
    /// A secret key others can read is refused.
    #[error("'{path}' is readable by others (mode {mode:o}): chmod 600 it")]
    OthersCanRead {
        /// The file.
        path: String,
        /// Its permission bits.
        mode: u32,
    },
    /// The model is signed already (or has trailing bytes).
    #[error("the file is already signed (or has trailing bytes)")]
    AlreadySigned,
    /// The bytes are not a loadable model.
    #[error("not a valid .pucl model: {0}")]
    InvalidModel(ModelError),
    /// Building or checking the signed container failed.
    #[error("{0}")]
    Container(ModelError),
    /// An error about one model file.
    #[error("'{path}': {source}")]
    Model {
        /// The model file.
        path: String,
        /// The cause.
        source: Box<SignError>,
    },
    /// Reading the model file.
    #[error(transparent)]
    Read(#[from] ReadError),
    /// Writing a file.
    #[error(transparent)]
    Write(#[from] WriteError),
}

const SECRET_HEADER: &str = "pucl-ed25519-secret-key v1";
const PUBLIC_HEADER: &str = "pucl-ed25519-public-key v1";

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

fn unhex32(s: &str) -> Option<[u8; 32]> {
    let s = s.trim();
    if s.len() != 64 || !s.is_ascii() {
        return None;
    }
    let mut out = [0u8; 32];
    for (k, o) in out.iter_mut().enumerate() {
        *o = u8::from_str_radix(&s[2 * k..2 * k + 2], 16).ok()?;
    }
    Some(out)
}

/// The public key file beside a secret key file: `KEY.pub`.
pub fn public_path(secret: &Path) -> PathBuf {
    let mut s = secret.as_os_str().to_owned();
    s.push(".pub");
    PathBuf::from(s)
}

/// The text of a public key file.
pub fn public_key_text(pk: &[u8; PUBLIC_KEY_LEN]) -> String {
    format!("{PUBLIC_HEADER}\n{}\n", hex(pk))
}

/// Generates a key pair from the OS random source and writes `out` (the secret seed, mode 0600) and
/// `out.pub` (the public key), each atomically. Refuses to overwrite an existing secret key. Returns the
/// public key file's path.
pub fn keygen(out: &Path) -> Result<PathBuf, SignError> {
    if out.exists() {
        return Err(SignError::KeyExists(out.display().to_string()));
    }
    let mut seed = [0u8; 32];
    getrandom::fill(&mut seed).map_err(SignError::NoRandomness)?;
    let key = SigningKey::from_bytes(&seed);
    let secret = format!("{SECRET_HEADER}\n{}\n", hex(&seed));
    write_atomic_mode(out, secret.as_bytes(), 0o600)?;
    let pub_path = public_path(out);
    write_atomic(
        &pub_path,
        public_key_text(&key.verifying_key().to_bytes()).as_bytes(),
    )?;
    Ok(pub_path)
}

fn cannot_read(path: &Path) -> impl Fn(std::io::Error) -> SignError + '_ {
    move |source| SignError::ReadKey {
        path: path.display().to_string(),
        source,
    }
}

fn read_key_file(path: &Path, header: &str) -> Result<[u8; 32], SignError> {
    let not_a_key = |reason: String| SignError::NotAKeyFile {
        path: path.display().to_string(),
        reason,
    };
    let meta = std::fs::metadata(path).map_err(cannot_read(path))?;
    if meta.len() > 4096 {
        return Err(not_a_key("too large".into()));
    }
    let text = std::fs::read_to_string(path).map_err(cannot_read(path))?;
    let mut lines = text.lines();
    if lines.next() != Some(header) {
        return Err(not_a_key(format!("expected the first line '{header}'")));
    }
    lines
        .next()
        .and_then(unhex32)
        .ok_or_else(|| SignError::BadKey(path.display().to_string()))
}

/// Reads a secret key file written by [`keygen`]. Refuses one that others can read (Unix mode & 0o077).
pub fn read_secret(path: &Path) -> Result<SigningKey, SignError> {
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let mode = std::fs::metadata(path)
            .map_err(cannot_read(path))?
            .permissions()
            .mode();
        if mode & 0o077 != 0 {
            return Err(SignError::OthersCanRead {
                path: path.display().to_string(),
                mode: mode & 0o777,
            });
        }
    }
    read_key_file(path, SECRET_HEADER).map(|seed| SigningKey::from_bytes(&seed))
}

/// Reads a public key file (`KEY.pub`).
pub fn read_public(path: &Path) -> Result<[u8; PUBLIC_KEY_LEN], SignError> {
    read_key_file(path, PUBLIC_HEADER)
}

/// Signs a `.pucl` file: `model ‖ "PSIG" ‖ counter ‖ Ed25519(model ‖ "PSIG" ‖ counter)`. The model must
/// load (`from_bytes`) and must not be signed already.
pub fn sign_bytes(model: &[u8], counter: u32, key: &SigningKey) -> Result<Vec<u8>, SignError> {
    ConstraintModel::from_bytes(model).map_err(|e| match signed::model_len(model) {
        Ok(n) if n < model.len() => SignError::AlreadySigned,
        _ => SignError::InvalidModel(e),
    })?;
    let mut msg = vec![0u8; model.len() + 8];
    let n = signed::signing_message(model, counter, &mut msg).map_err(SignError::Container)?;
    msg.truncate(n);
    let sig = key.sign(&msg);
    msg.extend_from_slice(&sig.to_bytes());
    // Check what a device will check.
    ConstraintModel::from_signed_bytes(&msg, &key.verifying_key().to_bytes())
        .map_err(SignError::Container)?;
    Ok(msg)
}

/// Where `pucl sign MODEL` writes by default: beside the model, `<stem>.signed.pucl`.
pub fn default_signed_path(model: &Path) -> PathBuf {
    let stem = model
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    model.with_file_name(format!("{stem}.signed.pucl"))
}

/// `pucl sign`: reads `model` and the secret `key`, writes the signed file atomically to `out` (default
/// [`default_signed_path`]). Returns the path written.
pub fn sign_file(
    model: &Path,
    key: &Path,
    counter: u32,
    out: Option<&Path>,
) -> Result<PathBuf, SignError> {
    let key = read_secret(key)?;
    let bytes = crate::read::read_limited(model)?;
    let signed = sign_bytes(&bytes, counter, &key).map_err(|e| SignError::Model {
        path: model.display().to_string(),
        source: Box::new(e),
    })?;
    let out = out.map_or_else(|| default_signed_path(model), Path::to_path_buf);
    write_atomic(&out, &signed)?;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    const CIRCLE: &[u8] = include_bytes!("../../core/tests/data/circle-handmade.pucl");

    #[test]
    fn keygen_sign_and_verify() {
        let dir = tempfile::tempdir().unwrap();
        let key = dir.path().join("k");
        let pub_path = keygen(&key).unwrap();
        assert_eq!(pub_path, dir.path().join("k.pub"));
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            assert_eq!(
                std::fs::metadata(&key).unwrap().permissions().mode() & 0o777,
                0o600
            );
        }
        assert!(keygen(&key).is_err(), "an existing key is not overwritten");
        let sk = read_secret(&key).unwrap();
        let pk = read_public(&pub_path).unwrap();
        assert_eq!(sk.verifying_key().to_bytes(), pk);
        // Two keys differ (OS randomness, no seed).
        let key2 = dir.path().join("k2");
        keygen(&key2).unwrap();
        assert_ne!(read_public(&public_path(&key2)).unwrap(), pk);

        let model = dir.path().join("m.pucl");
        std::fs::write(&model, CIRCLE).unwrap();
        let out = sign_file(&model, &key, 4, None).unwrap();
        assert_eq!(out, dir.path().join("m.signed.pucl"));
        let signed = std::fs::read(&out).unwrap();
        let v = signed::verify(&signed, &pk).unwrap();
        assert_eq!((v.model, v.counter), (CIRCLE, 4));
        assert!(sign_file(&out, &key, 4, None)
            .unwrap_err()
            .to_string()
            .contains("already signed"));
        // A secret key readable by others is refused.
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            std::fs::set_permissions(&key, std::fs::Permissions::from_mode(0o644)).unwrap();
            assert!(matches!(
                read_secret(&key),
                Err(SignError::OthersCanRead { mode: 0o644, .. })
            ));
        }
        assert!(
            read_public(&key).is_err(),
            "a secret key file is not a public key file"
        );
    }
}

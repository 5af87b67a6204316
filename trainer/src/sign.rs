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
use pucl_core::ConstraintModel;

use crate::atomic::{write_atomic, write_atomic_mode};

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
pub fn keygen(out: &Path) -> Result<PathBuf, String> {
    if out.exists() {
        return Err(format!("'{}' exists: not overwriting a key", out.display()));
    }
    let mut seed = [0u8; 32];
    getrandom::fill(&mut seed)
        .map_err(|e| format!("no randomness from the operating system: {e}"))?;
    let key = SigningKey::from_bytes(&seed);
    let secret = format!("{SECRET_HEADER}\n{}\n", hex(&seed));
    write_atomic_mode(out, secret.as_bytes(), 0o600).map_err(|e| e.to_string())?;
    let pub_path = public_path(out);
    write_atomic(
        &pub_path,
        public_key_text(&key.verifying_key().to_bytes()).as_bytes(),
    )
    .map_err(|e| e.to_string())?;
    Ok(pub_path)
}

fn read_key_file(path: &Path, header: &str) -> Result<[u8; 32], String> {
    let meta =
        std::fs::metadata(path).map_err(|e| format!("cannot read '{}': {e}", path.display()))?;
    if meta.len() > 4096 {
        return Err(format!(
            "'{}' is not a pucl key file (too large)",
            path.display()
        ));
    }
    let text = std::fs::read_to_string(path)
        .map_err(|e| format!("cannot read '{}': {e}", path.display()))?;
    let mut lines = text.lines();
    if lines.next() != Some(header) {
        return Err(format!(
            "'{}' is not a pucl key file (expected the first line '{header}')",
            path.display()
        ));
    }
    lines
        .next()
        .and_then(unhex32)
        .ok_or_else(|| format!("'{}': the key is not 64 hex digits", path.display()))
}

/// Reads a secret key file written by [`keygen`]. Refuses one that others can read (Unix mode & 0o077).
pub fn read_secret(path: &Path) -> Result<SigningKey, String> {
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let mode = std::fs::metadata(path)
            .map_err(|e| format!("cannot read '{}': {e}", path.display()))?
            .permissions()
            .mode();
        if mode & 0o077 != 0 {
            return Err(format!(
                "'{}' is readable by others (mode {:o}): chmod 600 it",
                path.display(),
                mode & 0o777
            ));
        }
    }
    read_key_file(path, SECRET_HEADER).map(|seed| SigningKey::from_bytes(&seed))
}

/// Reads a public key file (`KEY.pub`).
pub fn read_public(path: &Path) -> Result<[u8; PUBLIC_KEY_LEN], String> {
    read_key_file(path, PUBLIC_HEADER)
}

/// Signs a `.pucl` file: `model ‖ "PSIG" ‖ counter ‖ Ed25519(model ‖ "PSIG" ‖ counter)`. The model must
/// load (`from_bytes`) and must not be signed already.
pub fn sign_bytes(model: &[u8], counter: u32, key: &SigningKey) -> Result<Vec<u8>, String> {
    ConstraintModel::from_bytes(model).map_err(|e| match signed::model_len(model) {
        Ok(n) if n < model.len() => {
            "the file is already signed (or has trailing bytes)".to_string()
        }
        _ => format!("not a valid .pucl model: {e}"),
    })?;
    let mut msg = vec![0u8; model.len() + 8];
    let n = signed::signing_message(model, counter, &mut msg).map_err(|e| e.to_string())?;
    msg.truncate(n);
    let sig = key.sign(&msg);
    msg.extend_from_slice(&sig.to_bytes());
    // Check what a device will check.
    ConstraintModel::from_signed_bytes(&msg, &key.verifying_key().to_bytes())
        .map_err(|e| e.to_string())?;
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
) -> Result<PathBuf, String> {
    let key = read_secret(key)?;
    let bytes = crate::inspect::read_limited(model)?;
    let signed =
        sign_bytes(&bytes, counter, &key).map_err(|e| format!("'{}': {e}", model.display()))?;
    let out = out.map_or_else(|| default_signed_path(model), Path::to_path_buf);
    write_atomic(&out, &signed).map_err(|e| e.to_string())?;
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
            .contains("already signed"));
        // A secret key readable by others is refused.
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            std::fs::set_permissions(&key, std::fs::Permissions::from_mode(0o644)).unwrap();
            assert!(read_secret(&key)
                .unwrap_err()
                .contains("readable by others"));
        }
        assert!(
            read_public(&key).is_err(),
            "a secret key file is not a public key file"
        );
    }
}

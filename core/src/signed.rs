//! Signed models: a `.pucl` file followed by an Ed25519 signature trailer (see `FORMAT.md`, "Signed
//! files" and "Threat model").
//!
//! ```text
//! offset      size  field
//! 0           14+N  the .pucl file, unchanged (header, body, CRC-32)
//! 14+N        4     trailer magic  b"PSIG"
//! 18+N        4     rollback counter, u32 little-endian (the signer's release number of this model)
//! 22+N        64    Ed25519 signature (RFC 8032, pure Ed25519) of bytes 0 .. 22+N
//! ```
//!
//! The signature covers the whole file — header (magic, format version, length), body (metadata
//! included), CRC — and the trailer magic and counter. Verification is strict (`verify_strict`:
//! canonical `S`, no small-order `R` or key), so a signature cannot be altered into another valid one.

use ed25519_dalek::{Signature, VerifyingKey};

use crate::format::{split_frame, ModelError, FORMAT_VERSION, HEADER_LEN, MAGIC, TRAILER_LEN};
use crate::model::ConstraintModel;

/// The four bytes that open the signature trailer.
pub const SIGNATURE_MAGIC: [u8; 4] = *b"PSIG";
/// Length of an Ed25519 public key.
pub const PUBLIC_KEY_LEN: usize = 32;
/// Length of an Ed25519 signature.
pub const SIGNATURE_LEN: usize = 64;
/// Bytes of the trailer: magic, counter, signature.
pub const SIGNED_TRAILER_LEN: usize = 4 + 4 + SIGNATURE_LEN;

/// A signed file whose signature verified (the model itself is not validated yet).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Verified<'a> {
    /// The `.pucl` file without the trailer.
    pub model: &'a [u8],
    /// The rollback counter the signer put in the trailer.
    pub counter: u32,
}

/// The length `14 + N` of the `.pucl` file at the start of `bytes`, from its header (magic and version
/// checked, the same errors as `from_bytes`).
pub fn model_len(bytes: &[u8]) -> Result<usize, ModelError> {
    let magic_len = bytes.len().min(MAGIC.len());
    if bytes.get(..magic_len) != MAGIC.get(..magic_len) {
        return Err(ModelError::BadMagic);
    }
    let Some(header) = bytes.first_chunk::<HEADER_LEN>() else {
        return Err(ModelError::Truncated);
    };
    if u16::from_le_bytes([header[4], header[5]]) != FORMAT_VERSION {
        return Err(ModelError::UnsupportedVersion);
    }
    let n = u32::from_le_bytes([header[6], header[7], header[8], header[9]]) as usize;
    (HEADER_LEN + TRAILER_LEN)
        .checked_add(n)
        .ok_or(ModelError::Truncated)
}

/// The bytes a signer signs for `model` (a complete `.pucl` file) with rollback counter `counter`:
/// `model ‖ "PSIG" ‖ counter (u32 LE)`. Written into `out`; returns its length
/// (`model.len() + 8`), or `BufferTooSmall`.
pub fn signing_message(model: &[u8], counter: u32, out: &mut [u8]) -> Result<usize, ModelError> {
    let n = model.len() + 8;
    let dst = out.get_mut(..n).ok_or(ModelError::BufferTooSmall)?;
    let (m, rest) = dst.split_at_mut(model.len());
    m.copy_from_slice(model);
    rest[..4].copy_from_slice(&SIGNATURE_MAGIC);
    rest[4..].copy_from_slice(&counter.to_le_bytes());
    Ok(n)
}

/// Checks the frame and CRC of the model part, then the trailer and its Ed25519 signature against
/// `public_key`. Errors: the frame errors of `from_bytes` for the model part; [`ModelError::Unsigned`]
/// when the file ends where the `.pucl` file ends; [`ModelError::BadSignature`] when the trailer is
/// not exactly [`SIGNED_TRAILER_LEN`] bytes opening with [`SIGNATURE_MAGIC`], the key is not a valid
/// Ed25519 public key, or the signature does not verify.
pub fn verify<'a>(
    bytes: &'a [u8],
    public_key: &[u8; PUBLIC_KEY_LEN],
) -> Result<Verified<'a>, ModelError> {
    let len = model_len(bytes)?;
    let (model, trailer) = match bytes.split_at_checked(len) {
        Some(parts) => parts,
        None => return Err(ModelError::Truncated),
    };
    // Accidents first (cheap): the CRC of the model part.
    split_frame(model)?;
    if trailer.is_empty() {
        return Err(ModelError::Unsigned);
    }
    let Some((magic, rest)) = trailer.split_first_chunk::<4>() else {
        return Err(ModelError::BadSignature);
    };
    let Some((counter, sig)) = rest.split_first_chunk::<4>() else {
        return Err(ModelError::BadSignature);
    };
    let Ok(sig) = <&[u8; SIGNATURE_LEN]>::try_from(sig) else {
        return Err(ModelError::BadSignature);
    };
    if *magic != SIGNATURE_MAGIC {
        return Err(ModelError::BadSignature);
    }
    let key = VerifyingKey::from_bytes(public_key).map_err(|_| ModelError::BadSignature)?;
    let signed = bytes.get(..len + 8).ok_or(ModelError::BadSignature)?;
    key.verify_strict(signed, &Signature::from_bytes(sig))
        .map_err(|_| ModelError::BadSignature)?;
    Ok(Verified {
        model,
        counter: u32::from_le_bytes(*counter),
    })
}

impl<'a> ConstraintModel<'a> {
    /// Verifies a signed `.pucl` file against `public_key` ([`verify`]: CRC, then the Ed25519
    /// signature over the whole file and trailer), then validates the model like
    /// [`from_bytes`](Self::from_bytes). An unsigned file is [`ModelError::Unsigned`], a wrongly signed
    /// or tampered one [`ModelError::BadSignature`] (or a frame error).
    pub fn from_signed_bytes(
        bytes: &'a [u8],
        public_key: &[u8; PUBLIC_KEY_LEN],
    ) -> Result<ConstraintModel<'a>, ModelError> {
        let v = verify(bytes, public_key)?;
        ConstraintModel::from_bytes(v.model)
    }

    /// [`from_signed_bytes`](Self::from_signed_bytes) that also refuses, with
    /// [`ModelError::RolledBack`], a correctly signed file whose rollback counter is below
    /// `min_counter` (the highest counter the device has accepted, kept by the device in storage an
    /// attacker cannot rewind). Returns the model and its counter.
    pub fn from_signed_bytes_at_least(
        bytes: &'a [u8],
        public_key: &[u8; PUBLIC_KEY_LEN],
        min_counter: u32,
    ) -> Result<(ConstraintModel<'a>, u32), ModelError> {
        let v = verify(bytes, public_key)?;
        if v.counter < min_counter {
            return Err(ModelError::RolledBack);
        }
        Ok((ConstraintModel::from_bytes(v.model)?, v.counter))
    }
}

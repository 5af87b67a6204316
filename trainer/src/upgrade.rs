//! `pucl upgrade`: a `.pucl` file of format version 4 rewritten as version 5 without re-quantisation
//! (`core/FORMAT.md`, "Changes from version 4"): the pad that 4-aligns each layer's `weights` and
//! `channels` is inserted before them, the version, body length and CRC are rewritten, and the result
//! must load with `pucl-core`. Every other byte is kept, so the model, its verdicts and its metadata
//! are unchanged.

use pucl_core::format::{crc32, ALIGN, FORMAT_VERSION, HEADER_LEN, MAGIC, TRAILER_LEN};
use pucl_core::{ConstraintModel, ModelError};

/// The format version [`upgrade_v4`] reads.
pub const FROM_VERSION: u16 = 4;

/// Why a file could not be upgraded.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum UpgradeError {
    /// The file does not start with the `.pucl` magic or is shorter than a header.
    #[error("not a .pucl file")]
    NotPucl,
    /// The file is already of the version this pucl reads.
    #[error("already format version {FORMAT_VERSION}: nothing to upgrade")]
    Current,
    /// A version this command does not upgrade.
    #[error("format version {0}: `pucl upgrade` reads version {FROM_VERSION} files only")]
    Version(u16),
    /// A signed file: its signature covers the format version, so it cannot stay valid.
    #[error(
        "signed: upgrade the unsigned file and sign the result again with `pucl sign` (a signature \
         covers the format version)"
    )]
    Signed,
    /// The version-4 frame or body is damaged (length, CRC or a layer record).
    #[error("damaged version-{FROM_VERSION} file: {0}")]
    Damaged(&'static str),
    /// The rewritten file does not load (the version-4 body was not valid).
    #[error("the upgraded file does not load: {0}")]
    Invalid(ModelError),
}

/// For a file `pucl-core` refuses as `UnsupportedVersion`: the hint to upgrade it, if it is a
/// version-4 file (`None` otherwise).
pub fn hint(file: &[u8]) -> Option<&'static str> {
    (file.len() >= 6
        && file[..4] == MAGIC
        && u16::from_le_bytes([file[4], file[5]]) == FROM_VERSION)
        .then_some("format version 4: `pucl upgrade` rewrites it as version 5")
}

/// One postcard varint (unsigned LEB128) at `body[*at..]`, advancing `at`.
fn varint(body: &[u8], at: &mut usize) -> Result<usize, UpgradeError> {
    let mut v = 0usize;
    for shift in (0..35).step_by(7) {
        let b = *body
            .get(*at)
            .ok_or(UpgradeError::Damaged("a field runs past the body"))?;
        *at += 1;
        v |= usize::from(b & 0x7F) << shift;
        if b < 0x80 {
            return Ok(v);
        }
    }
    Err(UpgradeError::Damaged("a varint is too long"))
}

/// Copies a body field by field into `out`.
struct Copier<'a> {
    body: &'a [u8],
    at: usize,
    out: Vec<u8>,
}

impl Copier<'_> {
    /// Copies the next `len` bytes.
    fn copy(&mut self, len: usize) -> Result<(), UpgradeError> {
        let part = self
            .at
            .checked_add(len)
            .and_then(|to| self.body.get(self.at..to))
            .ok_or(UpgradeError::Damaged("a field runs past the body"))?;
        self.out.extend_from_slice(part);
        self.at += len;
        Ok(())
    }

    /// Copies the next varint and returns its value.
    fn varint(&mut self) -> Result<usize, UpgradeError> {
        let start = self.at;
        let v = varint(self.body, &mut self.at)?;
        self.out.extend_from_slice(&self.body[start..self.at]);
        Ok(v)
    }
}

/// `file` (a version-4 `.pucl` file) as a version-5 file.
pub fn upgrade_v4(file: &[u8]) -> Result<Vec<u8>, UpgradeError> {
    if file.len() < HEADER_LEN || file[..4] != MAGIC {
        return Err(UpgradeError::NotPucl);
    }
    match u16::from_le_bytes([file[4], file[5]]) {
        FROM_VERSION => {}
        FORMAT_VERSION => return Err(UpgradeError::Current),
        v => return Err(UpgradeError::Version(v)),
    }
    let n = u32::from_le_bytes([file[6], file[7], file[8], file[9]]) as usize;
    let end = HEADER_LEN
        .checked_add(n)
        .and_then(|e| e.checked_add(TRAILER_LEN))
        .filter(|&e| e <= file.len())
        .ok_or(UpgradeError::Damaged("shorter than its body length"))?;
    if end < file.len() {
        return Err(if file[end..].starts_with(b"PSIG") {
            UpgradeError::Signed
        } else {
            UpgradeError::Damaged("bytes after the CRC")
        });
    }
    let (covered, crc) = file.split_at(HEADER_LEN + n);
    if crc32(covered) != u32::from_le_bytes([crc[0], crc[1], crc[2], crc[3]]) {
        return Err(UpgradeError::Damaged("CRC mismatch"));
    }
    let body = &covered[HEADER_LEN..];

    // The body's fields in order (FORMAT.md, "Body"); only the layers' two sections get a pad.
    let mut c = Copier {
        body,
        at: 0,
        out: Vec::with_capacity(n + 32),
    };
    c.copy(1)?; // kind
    c.varint()?; // state_dim
    for _ in 0..4 {
        // inputs, normalisation, input_range, input_quant
        let len = c.varint()?;
        c.copy(len)?;
    }
    c.copy(4)?; // logit_scale
    let layers = c.varint()?;
    if layers > pucl_core::MAX_LAYERS {
        return Err(UpgradeError::Damaged("too many layers"));
    }
    for _ in 0..layers {
        c.varint()?; // out_dim
        if c.varint()? == 1 {
            c.copy(4)?; // LeakyReLU slope
        }
        for _ in 0..2 {
            // weights, channels: the pad that puts the section's first byte at a multiple of 4
            let mut content = c.at;
            let len = varint(body, &mut content)?;
            let pad = (ALIGN - (HEADER_LEN + c.out.len() + 1 + (content - c.at)) % ALIGN) % ALIGN;
            c.out.push(pad as u8);
            c.out.resize(c.out.len() + pad, 0);
            c.copy(content - c.at + len)?;
        }
        c.copy(1)?; // shift
    }
    c.copy(body.len().saturating_sub(c.at))?; // threshold .. verdict record, unchanged
    let out = c.out;

    let body_len = u32::try_from(out.len()).map_err(|_| UpgradeError::Damaged("too long"))?;
    let mut file5 = MAGIC.to_vec();
    file5.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
    file5.extend_from_slice(&body_len.to_le_bytes());
    file5.extend_from_slice(&out);
    let crc = crc32(&file5);
    file5.extend_from_slice(&crc.to_le_bytes());
    ConstraintModel::from_bytes(&file5).map_err(UpgradeError::Invalid)?;
    Ok(file5)
}

#[cfg(test)]
mod tests {
    use super::*;

    const V4_INT8: &[u8] = include_bytes!("../tests/data/circle-handmade-v4.pucl");
    const V4_F32: &[u8] = include_bytes!("../tests/data/circle-handmade-f32-v4.pucl");
    /// Session 24's int8 golden (format 5; session 25's quantiser writes short multipliers, so the
    /// current golden is a different quantisation of the same model).
    const V5_INT8: &[u8] = include_bytes!("../tests/data/circle-handmade-v5.pucl");
    const V5_F32: &[u8] = include_bytes!("../../core/tests/data/circle-handmade-f32.pucl");

    /// The hand-made golden files as version 4 (session 23's) become session 24's version-5 goldens,
    /// which `pucl-core`'s encoder wrote from the same quantisation: byte for byte.
    #[test]
    fn version_4_goldens_become_the_version_5_goldens() {
        assert_eq!(upgrade_v4(V4_INT8).unwrap(), V5_INT8);
        assert_eq!(upgrade_v4(V4_F32).unwrap(), V5_F32);
    }

    #[test]
    fn other_files_are_refused_with_a_reason() {
        assert!(matches!(upgrade_v4(V5_INT8), Err(UpgradeError::Current)));
        assert!(hint(V4_INT8).is_some() && hint(V5_INT8).is_none());
        assert!(matches!(upgrade_v4(b"PUCL"), Err(UpgradeError::NotPucl)));
        assert!(matches!(
            upgrade_v4(b"nope, not a model"),
            Err(UpgradeError::NotPucl)
        ));
        let mut v3 = V4_INT8.to_vec();
        v3[4] = 3;
        assert!(matches!(upgrade_v4(&v3), Err(UpgradeError::Version(3))));
        let mut signed = V4_INT8.to_vec();
        signed.extend_from_slice(b"PSIG");
        signed.extend_from_slice(&[0; 68]);
        assert!(matches!(upgrade_v4(&signed), Err(UpgradeError::Signed)));
        let mut flipped = V4_INT8.to_vec();
        flipped[40] ^= 1;
        assert!(matches!(
            upgrade_v4(&flipped),
            Err(UpgradeError::Damaged("CRC mismatch"))
        ));
        for cut in 1..V4_INT8.len() {
            assert!(upgrade_v4(&V4_INT8[..cut]).is_err(), "cut at {cut}");
        }
    }
}

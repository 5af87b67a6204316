//! `pucl keygen`, `pucl sign` and `pucl inspect --key` end to end, and inspect's refusal of large files;
//! `pucl upgrade` of a version-4 file.

use std::path::Path;
use std::process::Command;

fn pucl(dir: &Path, args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_pucl"))
        .current_dir(dir)
        .args(args)
        .output()
        .expect("the pucl binary runs");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn keygen_sign_inspect() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/point-circle.pucl");
    std::fs::copy(&model, d.join("m.pucl")).unwrap();

    let (ok, out, err) = pucl(d, &["keygen", "--out", "k"]);
    assert!(ok, "{err}");
    assert!(out.contains("k.pub"), "{out}");
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        assert_eq!(
            std::fs::metadata(d.join("k")).unwrap().permissions().mode() & 0o777,
            0o600
        );
    }
    let (ok, _, err) = pucl(d, &["keygen", "--out", "k"]);
    assert!(
        !ok && err.lines().count() == 1 && err.contains("exists"),
        "{err}"
    );

    let (ok, out, err) = pucl(d, &["sign", "m.pucl", "--key", "k", "--counter", "3"]);
    assert!(ok, "{err}");
    assert!(out.contains("m.signed.pucl"), "{out}");
    let (ok, out, err) = pucl(d, &["inspect", "m.signed.pucl", "--key", "k.pub"]);
    assert!(ok, "{err}");
    assert!(
        out.contains("rollback counter 3, verified") && out.contains("point-circle"),
        "{out}"
    );
    let (ok, out, _) = pucl(d, &["inspect", "m.signed.pucl"]);
    assert!(ok && out.contains("NOT verified"), "{out}");

    // Another key, a tampered file, an unsigned file: one-line errors.
    assert!(pucl(d, &["keygen", "--out", "other"]).0);
    let (ok, _, err) = pucl(d, &["inspect", "m.signed.pucl", "--key", "other.pub"]);
    assert!(
        !ok && err.lines().count() == 1 && err.contains("signature check failed"),
        "{err}"
    );
    let mut bytes = std::fs::read(d.join("m.signed.pucl")).unwrap();
    let n = bytes.len();
    bytes[n - 10] ^= 0x04;
    std::fs::write(d.join("t.pucl"), &bytes).unwrap();
    let (ok, _, err) = pucl(d, &["inspect", "t.pucl", "--key", "k.pub"]);
    assert!(
        !ok && err.lines().count() == 1 && err.contains("signature check failed"),
        "{err}"
    );
    let (ok, _, err) = pucl(d, &["inspect", "m.pucl", "--key", "k.pub"]);
    assert!(
        !ok && err.lines().count() == 1 && err.contains("not signed"),
        "{err}"
    );

    // A file over the size limit is refused with one line.
    let f = std::fs::File::create(d.join("big.pucl")).unwrap();
    f.set_len(64 << 20).unwrap();
    let (ok, _, err) = pucl(d, &["inspect", "big.pucl"]);
    assert!(
        !ok && err.lines().count() == 1 && err.contains("limit"),
        "{err}"
    );
}

/// A version-4 file: `inspect` refuses it with the hint, `upgrade` rewrites it in place as the
/// version-5 golden file of session 24 (byte for byte: the same quantisation), and a second
/// `upgrade` refuses it in one line.
#[test]
fn upgrade_a_version_4_file() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    std::fs::copy(
        root.join("tests/data/circle-handmade-v4.pucl"),
        d.join("m.pucl"),
    )
    .unwrap();
    let (ok, _, err) = pucl(d, &["inspect", "m.pucl"]);
    assert!(
        !ok && err.lines().count() == 1 && err.contains("pucl upgrade"),
        "{err}"
    );
    let (ok, out, err) = pucl(d, &["upgrade", "m.pucl"]);
    assert!(ok, "{err}");
    assert!(out.contains("201 -> 211 bytes"), "{out}");
    let golden = std::fs::read(root.join("tests/data/circle-handmade-v5.pucl")).unwrap();
    assert_eq!(std::fs::read(d.join("m.pucl")).unwrap(), golden);
    let (ok, _, err) = pucl(d, &["upgrade", "m.pucl"]);
    assert!(
        !ok && err.lines().count() == 1 && err.contains("already"),
        "{err}"
    );
    let (ok, out, err) = pucl(d, &["inspect", "m.pucl"]);
    assert!(ok && out.contains(".pucl v5"), "{out}{err}");
}

//! Property tests of the object and policy loaders: random bytes and random
//! mutations of the shipped files never panic, and every error names the file.

use std::path::{Path, PathBuf};

use pgcem_worker::assets::ObjectSpec;
use pgcem_worker::policy::load_prior;
use pgcem_worker::task::push::PushModel;
use proptest::prelude::*;

fn asset(rel: &str) -> Vec<u8> {
    std::fs::read(Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets").join(rel)).unwrap()
}

/// Overwrites, inserts or deletes bytes at positions below `limit`, or truncates.
fn mutate(bytes: &mut Vec<u8>, edits: &[(u8, usize, u8)], limit: usize) {
    for &(kind, at, b) in edits {
        let n = bytes.len().min(limit).max(1);
        let i = at % n;
        match kind % 4 {
            0 if i < bytes.len() => bytes[i] = b,
            1 => bytes.insert(i.min(bytes.len()), b),
            2 if i < bytes.len() => {
                bytes.remove(i);
            }
            3 => bytes.truncate(at % (bytes.len() + 1)),
            _ => {}
        }
    }
}

fn edits() -> impl Strategy<Value = Vec<(u8, usize, u8)>> {
    proptest::collection::vec((any::<u8>(), any::<usize>(), prop_oneof![b' '..=b'~', any::<u8>()]), 1..6)
}

fn file_with(bytes: &[u8], name: &str) -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join(name);
    std::fs::write(&path, bytes).unwrap();
    (dir, path)
}

fn check_object(bytes: &[u8]) -> Result<(), TestCaseError> {
    let (_dir, path) = file_with(bytes, "object.xml");
    if let Err(e) = PushModel::load(&ObjectSpec::Path(path.clone())) {
        let text = e.to_string();
        prop_assert!(text.contains(&path.display().to_string()), "error does not name the file: {text}");
        prop_assert!(!text.contains('\n'), "error is not one line: {text}");
    }
    Ok(())
}

fn check_policy(bytes: &[u8]) -> Result<(), TestCaseError> {
    let (_dir, path) = file_with(bytes, "policy.safetensors");
    if let Err(e) = load_prior(&path) {
        let text = e.to_string();
        prop_assert!(text.contains(&path.display().to_string()), "error does not name the file: {text}");
    }
    Ok(())
}

/// Length of the safetensors header (8-byte length plus the JSON), where mutations matter most.
fn header_len(bytes: &[u8]) -> usize {
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    8 + n.min(bytes.len())
}

#[test]
fn an_object_that_compiles_but_has_no_free_body_names_the_file() {
    let text = String::from_utf8(asset("objects/prism.xml")).unwrap();
    assert!(text.contains("<freejoint"));
    let fixed = text.replace("<freejoint name=\"object\"/>", "");
    let (_dir, path) = file_with(fixed.as_bytes(), "object.xml");
    let err = PushModel::load(&ObjectSpec::Path(path.clone())).err().expect("no free body: refused");
    let text = err.to_string();
    assert!(text.contains(&path.display().to_string()) && text.contains("free joint"), "{text}");
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn random_bytes_as_an_object_file_give_an_error_naming_it(
        bytes in proptest::collection::vec(any::<u8>(), 0..300)
    ) {
        check_object(&bytes)?;
    }

    #[test]
    fn mutations_of_a_shipped_object_load_or_give_an_error_naming_it(edits in edits()) {
        let mut bytes = asset("objects/prism.xml");
        let n = bytes.len();
        mutate(&mut bytes, &edits, n);
        check_object(&bytes)?;
    }

    #[test]
    fn random_bytes_as_a_policy_file_give_an_error_naming_it(
        bytes in proptest::collection::vec(any::<u8>(), 0..300)
    ) {
        check_policy(&bytes)?;
    }

    #[test]
    fn mutations_of_the_shipped_policy_load_or_give_an_error_naming_it(edits in edits()) {
        let mut bytes = asset("policy/push_prism.safetensors");
        let limit = header_len(&bytes);
        mutate(&mut bytes, &edits, limit);
        check_policy(&bytes)?;
    }
}

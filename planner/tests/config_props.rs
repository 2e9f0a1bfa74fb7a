//! Property tests of the config loader: random bytes and random mutations of the
//! shipped `configs/default.toml` never panic, and every error names the file.

use std::path::{Path, PathBuf};

use pgcem_planner::config::PlannerConfig;
use proptest::prelude::*;

fn shipped() -> Vec<u8> {
    std::fs::read(Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/default.toml")).unwrap()
}

/// One edit of a byte string: overwrite, insert, delete or truncate at `at`.
#[derive(Clone, Debug)]
enum Edit {
    Set(usize, u8),
    Insert(usize, u8),
    Delete(usize),
    Truncate(usize),
}

fn edit() -> impl Strategy<Value = Edit> {
    // printable bytes and TOML's own punctuation make the interesting mutations
    let byte = prop_oneof![b' '..=b'~', Just(b'\n'), any::<u8>()];
    prop_oneof![
        (any::<usize>(), byte.clone()).prop_map(|(i, b)| Edit::Set(i, b)),
        (any::<usize>(), byte).prop_map(|(i, b)| Edit::Insert(i, b)),
        any::<usize>().prop_map(Edit::Delete),
        any::<usize>().prop_map(Edit::Truncate),
    ]
}

fn apply(bytes: &mut Vec<u8>, edits: &[Edit]) {
    for e in edits {
        let n = bytes.len().max(1);
        match *e {
            Edit::Set(i, b) if !bytes.is_empty() => bytes[i % n] = b,
            Edit::Insert(i, b) => bytes.insert(i % (bytes.len() + 1), b),
            Edit::Delete(i) if !bytes.is_empty() => {
                bytes.remove(i % n);
            }
            Edit::Truncate(i) => bytes.truncate(i % (bytes.len() + 1)),
            _ => {}
        }
    }
}

fn check(bytes: &[u8]) -> Result<(), TestCaseError> {
    let dir = tempfile::tempdir().unwrap();
    let path: PathBuf = dir.path().join("cfg.toml");
    std::fs::write(&path, bytes).unwrap();
    if let Err(e) = PlannerConfig::load(&path) {
        let text = e.to_string();
        prop_assert!(text.contains(&path.display().to_string()), "error does not name the file: {text}");
        prop_assert!(!text.contains('\n'), "error is not one line: {text}");
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn random_bytes_give_an_error_naming_the_file(bytes in proptest::collection::vec(any::<u8>(), 0..400)) {
        check(&bytes)?;
    }

    #[test]
    fn mutations_of_the_shipped_config_give_a_config_or_an_error_naming_the_file(
        edits in proptest::collection::vec(edit(), 1..6)
    ) {
        let mut bytes = shipped();
        apply(&mut bytes, &edits);
        check(&bytes)?;
    }
}

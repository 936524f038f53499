//! The signal path of `fsio`: temporaries still being written are removed on request. A binary of
//! its own, because the removal is process-wide and would race other tests' writers.

use std::io::Write;

use brushcam::fsio::{remove_pending_temporaries, AtomicFile};

#[test]
fn pending_temporaries_are_removed_on_request() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("out.bin");
    let mut f = AtomicFile::create(&p).unwrap();
    f.write_all(b"x").unwrap();
    f.flush().unwrap();
    let before = std::fs::read_dir(dir.path()).unwrap().count();
    assert_eq!(before, 1, "the temporary exists while writing");
    assert_eq!(remove_pending_temporaries(), 1);
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
    assert!(!p.exists());
    // Committing after the temporary vanished is an error, not a silent success.
    assert!(f.commit().is_err());
    assert_eq!(remove_pending_temporaries(), 0);
}

//! Reading a small text file that a user names (a configuration): only a regular file, and at
//! most a bounded number of bytes. A FIFO given as `--config` hung every tool (opening one
//! waits for a writer), and `/dev/zero` or `/dev/urandom` passed a size check by `stat` (they
//! report 0 bytes) and were read until out of memory (issue #21).

use std::io::Read;
use std::os::unix::fs::{FileTypeExt, OpenOptionsExt};

/// The contents of the regular file at `path`, of at most `max_bytes` bytes, as UTF-8; or
/// why not, in words (the caller names the file).
pub fn read_regular(path: &str, max_bytes: u64) -> Result<String, String> {
    // O_NONBLOCK: opening a FIFO for reading must not wait for a writer (it is refused below,
    // by its type, without being read).
    let file = std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NONBLOCK)
        .open(path)
        .map_err(|e| format!("cannot read: {e}"))?;
    let kind = file
        .metadata()
        .map_err(|e| format!("cannot read: {e}"))?
        .file_type();
    if !kind.is_file() {
        let what = if kind.is_fifo() {
            "a FIFO"
        } else if kind.is_char_device() {
            "a character device"
        } else if kind.is_block_device() {
            "a block device"
        } else if kind.is_socket() {
            "a socket"
        } else if kind.is_dir() {
            "a directory"
        } else {
            "not a regular file"
        };
        return Err(format!("is {what}, not a regular file"));
    }
    let mut bytes = Vec::new();
    file.take(max_bytes + 1)
        .read_to_end(&mut bytes)
        .map_err(|e| format!("cannot read: {e}"))?;
    if bytes.len() as u64 > max_bytes {
        return Err(format!(
            "is larger than {max_bytes} bytes: not a configuration file"
        ));
    }
    String::from_utf8(bytes).map_err(|e| format!("is not UTF-8 text: {e}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_small_regular_files_are_read() {
        let dir = std::env::temp_dir().join(format!("mg-file-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let ok = dir.join("ok.ron");
        std::fs::write(&ok, "(a: 1)").unwrap();
        assert_eq!(read_regular(ok.to_str().unwrap(), 100).unwrap(), "(a: 1)");
        let big = dir.join("big.ron");
        std::fs::write(&big, vec![b' '; 101]).unwrap();
        assert!(
            read_regular(big.to_str().unwrap(), 100)
                .unwrap_err()
                .contains("larger than 100")
        );
        // A FIFO: refused at once, no writer waited for.
        let fifo = dir.join("fifo");
        let c = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
        // SAFETY: mkfifo with a valid C path.
        assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
        let t = std::time::Instant::now();
        assert!(
            read_regular(fifo.to_str().unwrap(), 100)
                .unwrap_err()
                .contains("a FIFO")
        );
        assert!(t.elapsed() < std::time::Duration::from_secs(1));
        // Devices that read forever: refused by their type, unread.
        for dev in ["/dev/zero", "/dev/urandom"] {
            let e = read_regular(dev, 1 << 20).unwrap_err();
            assert!(e.contains("a character device"), "{dev}: {e}");
        }
        assert!(
            read_regular(dir.to_str().unwrap(), 100)
                .unwrap_err()
                .contains("a directory")
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}

//! Input files read with a bound on their size, so that a wrong path (`/dev/zero`, a video, a
//! log of gigabytes) is refused at once, naming the file, instead of being read for minutes.

use std::io::Read;

/// The largest scenario (settings) file read: a scenario with a hundred quadrotors' positions
/// is a few kilobytes.
pub const MAX_SETTINGS_BYTES: u64 = 4 << 20;

/// The largest data file read (a trajectory CSV, a scene or a plan request as JSON): a belief
/// of 200 quadrotors as JSON is about 10 MB.
pub const MAX_DATA_BYTES: u64 = 256 << 20;

/// Reads UTF-8 text from `reader` (a file or standard input), refusing more than `limit` bytes
/// with an [`std::io::ErrorKind::FileTooLarge`] error that says the bound.
///
/// # Errors
/// The reader's own errors, text that is not UTF-8, more than `limit` bytes.
pub fn read_text(reader: impl Read, limit: u64) -> std::io::Result<String> {
    let mut bytes = Vec::new();
    reader.take(limit + 1).read_to_end(&mut bytes)?;
    if bytes.len() as u64 > limit {
        return Err(std::io::Error::new(
            std::io::ErrorKind::FileTooLarge,
            format!("larger than {} MiB, more than any input occtrack reads; is it the right file?", limit >> 20),
        ));
    }
    String::from_utf8(bytes).map_err(|e| {
        let at = e.utf8_error().valid_up_to();
        std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!("not UTF-8 text (byte {at} is not valid UTF-8): is it the right file?"),
        )
    })
}

/// [`read_text`] of the file at `path`.
///
/// # Errors
/// As [`read_text`], and the file's opening.
/// The errors of opening are said in plain words (`no such file`, `permission denied`, `a
/// folder, not a file`) rather than with the system's error numbers.
pub fn read_file(path: &std::path::Path, limit: u64) -> std::io::Result<String> {
    use std::io::{Error, ErrorKind};
    let plain = |e: Error| match e.kind() {
        ErrorKind::NotFound => Error::new(ErrorKind::NotFound, "no such file"),
        ErrorKind::PermissionDenied => Error::new(ErrorKind::PermissionDenied, "permission denied"),
        ErrorKind::IsADirectory => Error::new(ErrorKind::IsADirectory, "a folder, not a file"),
        _ => e,
    };
    if std::fs::metadata(path).is_ok_and(|m| m.is_dir()) {
        return Err(Error::new(ErrorKind::IsADirectory, "a folder, not a file"));
    }
    read_text(std::fs::File::open(path).map_err(plain)?, limit).map_err(plain)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_endless_input_is_refused_after_the_bound() {
        // An endless stream of zeros (what /dev/zero gives): refused after limit + 1 bytes.
        let err = read_text(std::io::repeat(0), 1 << 20).unwrap_err();
        assert_eq!(err.kind(), std::io::ErrorKind::FileTooLarge);
        assert!(err.to_string().contains("1 MiB"), "{err}");
        assert_eq!(read_text(&b"x = 1\n"[..], 6).unwrap(), "x = 1\n", "exactly the bound is read");
        assert_eq!(read_text(&[0xff, 0xfe][..], 10).unwrap_err().kind(), std::io::ErrorKind::InvalidData);
    }

    #[test]
    fn opening_errors_are_said_in_plain_words() {
        let dir = std::env::temp_dir();
        let missing = dir.join(format!("occtrack-no-such-file-{}", std::process::id()));
        assert_eq!(read_file(&missing, 10).unwrap_err().to_string(), "no such file");
        assert_eq!(read_file(&dir, 10).unwrap_err().to_string(), "a folder, not a file");
        let e = read_text(&b"ok\xff"[..], 10).unwrap_err().to_string();
        assert!(e.starts_with("not UTF-8 text (byte 2"), "{e}");
    }
}

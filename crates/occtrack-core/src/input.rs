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
    String::from_utf8(bytes).map_err(|e| std::io::Error::new(std::io::ErrorKind::InvalidData, e))
}

/// [`read_text`] of the file at `path`.
///
/// # Errors
/// As [`read_text`], and the file's opening.
pub fn read_file(path: &std::path::Path, limit: u64) -> std::io::Result<String> {
    read_text(std::fs::File::open(path)?, limit)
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
}

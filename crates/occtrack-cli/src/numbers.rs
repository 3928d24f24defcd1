//! Value parsers for the number flags: clap names the flag and the value, these say in plain
//! words what the flag expects (Rust's own `invalid digit found in string` says neither).

/// A whole number ≥ 0 (counts, steps, team sizes, indices).
pub fn whole(s: &str) -> Result<usize, String> {
    s.trim().parse::<usize>().map_err(|_| expected("a whole number such as 3", s))
}

/// A seed: a whole number from 0 to 2⁶⁴ − 1.
pub fn seed(s: &str) -> Result<u64, String> {
    s.trim().parse::<u64>().map_err(|_| expected("a whole number from 0 to 18446744073709551615", s))
}

/// A TCP port, 1 to 65535.
pub fn port(s: &str) -> Result<u16, String> {
    match s.trim().parse::<u16>() {
        Ok(p) if p > 0 => Ok(p),
        _ => Err(expected("a port number from 1 to 65535", s)),
    }
}

/// A finite decimal number (`0.5`, `1e-3`).
pub fn number(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(x) if x.is_finite() => Ok(x),
        _ => Err(expected("a finite number such as 0.5", s)),
    }
}

fn expected(what: &str, got: &str) -> String {
    let hint = if got.trim().starts_with('-') && what.starts_with("a whole") { " (it cannot be negative)" } else { "" };
    format!("expected {what}{hint}, got '{}'", occtrack_core::error::shorten(got, occtrack_core::error::MAX_ECHO))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_parser_says_what_it_expects() {
        assert_eq!(whole("12"), Ok(12));
        assert_eq!(seed("0"), Ok(0));
        assert_eq!(port("7447"), Ok(7447));
        assert_eq!(number("1e-3"), Ok(1e-3));
        assert_eq!(whole("-5").unwrap_err(), "expected a whole number such as 3 (it cannot be negative), got '-5'");
        assert!(whole("ten").unwrap_err().contains("got 'ten'"));
        assert!(whole("1.5").unwrap_err().starts_with("expected a whole number"));
        assert!(seed("-1").unwrap_err().contains("cannot be negative"));
        assert!(port("0").unwrap_err().contains("1 to 65535"));
        assert!(port("70000").unwrap_err().contains("1 to 65535"));
        assert!(number("abc").unwrap_err().contains("a finite number"));
        assert!(number("inf").is_err() && number("NaN").is_err());
    }
}

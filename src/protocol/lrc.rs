//! The longitudinal redundancy check that ends every GSP line.
//!
//! Two's complement of the byte sum of the line's body (everything after the
//! start character and before the `:`), modulo 256, written as two uppercase
//! hex digits. Pure arithmetic; no framing knowledge lives here.

/// LRC of `body`: the value that makes the byte sum of `body` plus the LRC zero mod 256.
pub fn lrc(body: &[u8]) -> u8 {
    let sum = body.iter().fold(0u8, |acc, b| acc.wrapping_add(*b));
    sum.wrapping_neg()
}

/// Parses two hex digits (either case) into the checksum they spell.
pub fn parse_hex(digits: &str) -> Option<u8> {
    if digits.len() != 2 || !digits.bytes().all(|b| b.is_ascii_hexdigit()) {
        return None;
    }
    u8::from_str_radix(digits, 16).ok()
}

/// Splits `line` (without start character) into body and checksum when it ends in `:CC`.
///
/// Returns `(body, None)` when there is no checksum suffix, and an error when a
/// `:` is present but is not followed by exactly two hex digits.
pub fn split_checksum(line: &str) -> Result<(&str, Option<u8>), BadSuffix> {
    match line.rfind(':') {
        Some(pos) if line.len() - pos == 3 => {
            let cc = parse_hex(&line[pos + 1..]).ok_or(BadSuffix)?;
            Ok((&line[..pos], Some(cc)))
        }
        Some(_) => Err(BadSuffix),
        None => Ok((line, None)),
    }
}

/// A `:` that does not introduce two hex digits at the end of the line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("a checksum is `:` and two hex digits at the end of the line")]
pub struct BadSuffix;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lrc_matches_the_worked_example_of_the_specification() {
        assert_eq!(lrc(b"1 1 move abs 45000"), 0x38);
        assert_eq!(lrc(b"01 1 move abs 45000"), 0x08);
    }

    #[test]
    fn body_plus_lrc_sums_to_zero() {
        let body = b"01 0 05 get pos";
        let total = body.iter().fold(lrc(body), |a, b| a.wrapping_add(*b));
        assert_eq!(total, 0);
    }

    #[test]
    fn split_checksum_separates_a_two_digit_suffix() {
        assert_eq!(split_checksum("01 0 get id:3A"), Ok(("01 0 get id", Some(0x3A))));
        assert_eq!(split_checksum("01 0 get id"), Ok(("01 0 get id", None)));
        assert_eq!(split_checksum("01 0 get id:3"), Err(BadSuffix));
        assert_eq!(split_checksum("01 0 get id:ZZ"), Err(BadSuffix));
    }
}

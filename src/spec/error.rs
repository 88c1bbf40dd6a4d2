//! The one error type of spec validation: which field, and what is wrong with it.

use serde::Serialize;

/// A rejected spec. `field` is the path into the submitted JSON (`scenario.speed_kmh`,
/// `axes.link[1]`); `message` says what is allowed and what was given.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, thiserror::Error)]
#[error("{field}: {message}")]
pub struct SpecError {
    pub field: String,
    pub message: String,
}

impl SpecError {
    pub fn new(field: impl Into<String>, message: impl Into<String>) -> Self {
        Self {
            field: field.into(),
            message: message.into(),
        }
    }
}

/// Joins a parent path and a child name: `join("scenario", "speed_kmh")`.
pub fn join(parent: &str, child: &str) -> String {
    if parent.is_empty() {
        child.to_string()
    } else {
        format!("{parent}.{child}")
    }
}

/// Deserialises `value` into `T`, reporting the path of a type error or unknown field (and of
/// an array written for an object, which serde would read by position: [`super::shape`]).
pub fn from_value<T: serde::de::DeserializeOwned + utoipa::ToSchema + 'static>(
    value: &serde_json::Value,
    path: &str,
) -> Result<T, SpecError> {
    super::shape::objects_as_objects::<T>(value, path)?;
    serde_path_to_error::deserialize(value).map_err(|e| {
        let inner = e.path().to_string();
        let mut field = if inner == "." {
            path.to_string()
        } else {
            join(path, &inner)
        };
        let message = readable_expectation(&e.inner().to_string());
        // serde reports a missing field at its parent; name the field itself.
        if let Some(name) = message
            .strip_prefix("missing field `")
            .and_then(|r| r.split('`').next())
        {
            field = join(&field, name);
        }
        // An unknown field is reported at its parent too; name it.
        if let Some(name) = message
            .strip_prefix("unknown field `")
            .and_then(|r| r.split('`').next())
        {
            if !field.ends_with(name) {
                field = join(&field, name);
            }
        }
        SpecError::new(field, message)
    })
}

/// serde names the Rust type it expected ("expected struct PixelModelDto with 5 elements",
/// "expected f64"): a user is told of JSON types instead. Only serde's own ", expected ..." at
/// the end is rewritten, never text the user sent.
fn readable_expectation(message: &str) -> String {
    let Some(at) = message.rfind(", expected ") else {
        return message.to_string();
    };
    let (head, tail) = message.split_at(at + ", expected ".len());
    let (what, rest) = tail.split_at(tail.find([' ', ',']).map_or(tail.len(), |i| i));
    let json = match what {
        "struct" => {
            // "struct Name", then perhaps " with N elements" (a JSON array given for an object).
            let after = rest
                .trim_start()
                .trim_start_matches(|c: char| c.is_alphanumeric() || c == '_');
            let after = after
                .strip_prefix(" with ")
                .and_then(|r| {
                    r.split_once(" element")
                        .map(|(_, r)| r.trim_start_matches('s'))
                })
                .unwrap_or(after);
            return format!("{head}a JSON object{after}");
        }
        "f64" | "f32" => "a number",
        "u8" | "u16" | "u32" | "u64" | "usize" => "a whole number, 0 or more",
        "i32" | "i64" => "a whole number",
        _ => return message.to_string(),
    };
    format!("{head}{json}{rest}")
}

/// Range checks with messages in interval notation: `must be in (0, 300], got -5`.
#[derive(Debug, Clone, Copy)]
pub struct Range {
    pub lo: f64,
    pub lo_open: bool,
    pub hi: f64,
    pub hi_open: bool,
}

impl Range {
    pub const fn closed(lo: f64, hi: f64) -> Self {
        Self {
            lo,
            lo_open: false,
            hi,
            hi_open: false,
        }
    }
    pub const fn open_closed(lo: f64, hi: f64) -> Self {
        Self {
            lo,
            lo_open: true,
            hi,
            hi_open: false,
        }
    }
    pub const fn closed_open(lo: f64, hi: f64) -> Self {
        Self {
            lo,
            lo_open: false,
            hi,
            hi_open: true,
        }
    }
    pub const fn open(lo: f64, hi: f64) -> Self {
        Self {
            lo,
            lo_open: true,
            hi,
            hi_open: true,
        }
    }

    pub fn contains(&self, x: f64) -> bool {
        let above = if self.lo_open {
            x > self.lo
        } else {
            x >= self.lo
        };
        let below = if self.hi_open {
            x < self.hi
        } else {
            x <= self.hi
        };
        x.is_finite() && above && below
    }

    pub fn check(&self, field: &str, x: f64) -> Result<f64, SpecError> {
        if self.contains(x) {
            Ok(x)
        } else {
            Err(SpecError::new(
                field,
                format!("must be in {self}, got {}", number(x)),
            ))
        }
    }
}

impl std::fmt::Display for Range {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{}{}, {}{}",
            if self.lo_open { "(" } else { "[" },
            self.lo,
            self.hi,
            if self.hi_open { ")" } else { "]" }
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn range_messages_use_interval_notation() {
        let e = Range::open_closed(0.0, 300.0)
            .check("scenario.speed_kmh", -5.0)
            .unwrap_err();
        assert_eq!(
            e.to_string(),
            "scenario.speed_kmh: must be in (0, 300], got -5"
        );
        assert!(Range::closed(0.0, 1.0).check("x", f64::NAN).is_err());
    }
}

/// A number as an error message shows it: plain where plain reads well (10, 0.5, 1e-4 as
/// 0.0001), in exponent form for the very large and the very small (1e-300, not 300 zeros).
pub fn number(x: f64) -> String {
    let a = x.abs();
    if a == 0.0 || !a.is_finite() || (1e-4..1e15).contains(&a) {
        format!("{x}")
    } else {
        format!("{x:e}")
    }
}

#[cfg(test)]
mod number_tests {
    #[test]
    fn numbers_in_messages_read_as_written() {
        assert_eq!(super::number(10.0), "10");
        assert_eq!(super::number(0.5), "0.5");
        assert_eq!(super::number(-5.0), "-5");
        assert_eq!(super::number(1e-300), "1e-300");
        assert_eq!(super::number(1e308), "1e308");
    }

    #[test]
    fn a_type_error_names_json_not_rust_types() {
        let r = super::readable_expectation;
        assert_eq!(
            r("invalid type: integer `5`, expected struct PixelModelDto"),
            "invalid type: integer `5`, expected a JSON object"
        );
        assert_eq!(
            r("invalid length 0, expected struct PixelModelDto with 5 elements"),
            "invalid length 0, expected a JSON object"
        );
        assert_eq!(
            r("invalid type: string \"fast\", expected f64"),
            "invalid type: string \"fast\", expected a number"
        );
        assert_eq!(
            r("invalid value: integer `-1`, expected u32"),
            "invalid value: integer `-1`, expected a whole number, 0 or more"
        );
        // What the user wrote is left alone; only serde's last clause is read.
        assert_eq!(
            r("unknown variant `expected struct Q`, expected one of `a`, `b`"),
            "unknown variant `expected struct Q`, expected one of `a`, `b`"
        );
    }
}

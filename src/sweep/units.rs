//! Exact decimal numbers with units, converted to SI by rounding to f64 exactly once.
//!
//! `"9 mm"` becomes the decimal 9 × 10⁻³, formatted as `9e-3` and parsed by Rust's correctly
//! rounded `f64` parser, so it is bit-identical to `0.009`; multiplying 9.0 by 0.001 is not
//! (0.009000000000000001). Every unit factor here is a power of ten, so the conversion is exact
//! up to the single final rounding.

/// Physical dimension of a parameter.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Dimension {
    Length,
    Pressure,
    Density,
    Speed,
    Time,
    Dimensionless,
}

impl Dimension {
    /// Units accepted for this dimension and their power-of-ten factor to SI.
    pub fn units(&self) -> &'static [(&'static str, i32)] {
        match self {
            Dimension::Length => &[("m", 0), ("cm", -2), ("mm", -3), ("um", -6), ("µm", -6)],
            Dimension::Pressure => &[("Pa", 0), ("kPa", 3), ("MPa", 6), ("GPa", 9)],
            Dimension::Density => &[("kg/m^3", 0), ("kg/m3", 0), ("g/cm^3", 3), ("g/cm3", 3)],
            Dimension::Speed => &[("m/s", 0), ("cm/s", -2), ("mm/s", -3)],
            Dimension::Time => &[("s", 0), ("ms", -3), ("us", -6), ("µs", -6)],
            Dimension::Dimensionless => &[("", 0)],
        }
    }
    pub fn si_unit(&self) -> &'static str {
        match self {
            Dimension::Length => "m",
            Dimension::Pressure => "Pa",
            Dimension::Density => "kg/m^3",
            Dimension::Speed => "m/s",
            Dimension::Time => "s",
            Dimension::Dimensionless => "",
        }
    }
    pub fn unit_list(&self) -> String {
        self.units()
            .iter()
            .map(|(u, _)| *u)
            .filter(|u| !u.is_empty())
            .collect::<Vec<_>>()
            .join(", ")
    }
}

/// A decimal number: `digits` × 10^`exponent`, sign separate.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Decimal {
    pub negative: bool,
    pub digits: String,
    pub exponent: i64,
}

impl Decimal {
    /// Parses `[-+]digits[.digits][e[-+]digits]`.
    pub fn parse(text: &str) -> Option<Decimal> {
        let text = text.trim().replace('_', "");
        let (negative, rest) = match text.strip_prefix('-') {
            Some(r) => (true, r.to_string()),
            None => (false, text.strip_prefix('+').unwrap_or(&text).to_string()),
        };
        let (mantissa, exponent) = match rest.find(['e', 'E']) {
            Some(at) => (&rest[..at], rest[at + 1..].parse::<i64>().ok()?),
            None => (rest.as_str(), 0),
        };
        let (whole, fraction) = match mantissa.find('.') {
            Some(at) => (&mantissa[..at], &mantissa[at + 1..]),
            None => (mantissa, ""),
        };
        if whole.is_empty() && fraction.is_empty() {
            return None;
        }
        if !whole.chars().all(|c| c.is_ascii_digit())
            || !fraction.chars().all(|c| c.is_ascii_digit())
        {
            return None;
        }
        let mut digits = format!("{whole}{fraction}");
        let mut exponent = exponent - fraction.len() as i64;
        // Canonical form: no leading zeros, no trailing zeros.
        let trimmed = digits.trim_start_matches('0');
        digits = if trimmed.is_empty() {
            "0".to_string()
        } else {
            trimmed.to_string()
        };
        while digits.len() > 1 && digits.ends_with('0') {
            digits.pop();
            exponent += 1;
        }
        if digits == "0" {
            exponent = 0;
        }
        Some(Decimal {
            negative: negative && digits != "0",
            digits,
            exponent,
        })
    }

    pub fn scaled(&self, power_of_ten: i32) -> Decimal {
        let mut d = self.clone();
        if d.digits != "0" {
            d.exponent += power_of_ten as i64;
        }
        d
    }

    /// The correctly rounded f64 value.
    pub fn to_f64(&self) -> f64 {
        let sign = if self.negative { "-" } else { "" };
        format!("{sign}{}e{}", self.digits, self.exponent)
            .parse::<f64>()
            .unwrap_or(f64::NAN)
    }
}

/// Error of [`parse_quantity`]: the message names what was expected.
#[derive(Debug, PartialEq)]
pub struct QuantityError(pub String);

/// Parses `"<number> <unit>"` (or a bare number for dimensionless values) into SI.
pub fn parse_quantity(text: &str, dimension: Dimension) -> Result<f64, QuantityError> {
    let text = text.trim();
    let split = text
        .char_indices()
        .find(|&(_, c)| !(c.is_ascii_digit() || matches!(c, '.' | '-' | '+' | 'e' | 'E' | '_')))
        .map(|(i, _)| i)
        .unwrap_or(text.len());
    // A unit starting with 'e' (none do) would be ambiguous; numbers like "2e-3" stay whole.
    let (number, unit) = text.split_at(split);
    let unit = unit.trim();
    let decimal = Decimal::parse(number)
        .ok_or_else(|| QuantityError(format!("'{text}' is not a number with a unit")))?;
    let factor = dimension
        .units()
        .iter()
        .find(|(u, _)| *u == unit)
        .map(|(_, f)| *f);
    match factor {
        Some(f) => Ok(decimal.scaled(f).to_f64()),
        None if unit.is_empty() => Err(QuantityError(format!(
            "'{text}' needs a unit ({}), or give a bare number in {}",
            dimension.unit_list(),
            dimension.si_unit()
        ))),
        None => Err(QuantityError(format!(
            "unit '{unit}' is not a unit of {:?}; allowed: {}",
            dimension,
            if dimension == Dimension::Dimensionless {
                "none".to_string()
            } else {
                dimension.unit_list()
            }
        ))),
    }
}

//! Validated numeric flag values: every numeric flag of every command parses through one of
//! these, so `NaN`, `inf` and out-of-range numbers are refused by clap with the flag's name
//! and the allowed range (`error: invalid value 'NaN' for '--fps <FPS>': ...`).

fn parse(v: &str) -> Result<f64, String> {
    let x: f64 = v
        .trim()
        .parse()
        .map_err(|_| format!("`{v}` is not a number"))?;
    if !x.is_finite() {
        return Err(format!("`{v}` is not a finite number"));
    }
    Ok(x)
}

/// A finite number.
pub fn finite_f64(v: &str) -> Result<f64, String> {
    parse(v)
}

/// A finite number > 0.
pub fn positive_f64(v: &str) -> Result<f64, String> {
    let x = parse(v)?;
    if x > 0.0 {
        Ok(x)
    } else {
        Err(format!("{x} must be > 0"))
    }
}

/// A finite number >= 0.
pub fn non_negative_f64(v: &str) -> Result<f64, String> {
    let x = parse(v)?;
    if x >= 0.0 {
        Ok(x)
    } else {
        Err(format!("{x} must be >= 0"))
    }
}

/// A frame rate in (0, 10000] frames per second.
pub fn fps_f64(v: &str) -> Result<f64, String> {
    let x = parse(v)?;
    if x > 0.0 && x <= 10_000.0 {
        Ok(x)
    } else {
        Err(format!("{x} must be a frame rate in (0, 10000]"))
    }
}

/// f32 versions (flags stored as f32).
pub fn positive_f32(v: &str) -> Result<f32, String> {
    positive_f64(v).map(|x| x as f32)
}

/// A finite f32 >= 0.
pub fn non_negative_f32(v: &str) -> Result<f32, String> {
    non_negative_f64(v).map(|x| x as f32)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn refuses_nan_inf_and_out_of_range() {
        assert_eq!(positive_f64("2.5"), Ok(2.5));
        assert!(positive_f64("0").is_err());
        assert!(positive_f64("-1").is_err());
        assert!(positive_f64("NaN").unwrap_err().contains("finite"));
        assert!(finite_f64("inf").is_err());
        assert!(finite_f64("abc").unwrap_err().contains("not a number"));
        assert_eq!(non_negative_f64("0"), Ok(0.0));
        assert!(non_negative_f64("-0.1").is_err());
        assert!(fps_f64("0").is_err());
        assert!(fps_f64("1e9").is_err());
        assert_eq!(fps_f64("30"), Ok(30.0));
    }
}

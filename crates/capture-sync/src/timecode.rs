//! SMPTE timecodes: `HH:MM:SS:FF` (non-drop) and `HH:MM:SS;FF` (drop-frame).
//!
//! A timecode counts frames at the *nominal* integer rate (30 for 29.97, 60 for 59.94). The
//! frame number it names is converted to seconds with the file's *exact* rate, which puts
//! cameras of different rates on one clock. Drop-frame (only for 30000/1001 and 60000/1001)
//! skips frame numbers 0-1 (0-3 at 60) at the start of every minute except every tenth.

use ipet_core::sync::Rational;

/// A parsed timecode.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Timecode {
    /// Hours 0-23.
    pub hours: u32,
    /// Minutes 0-59.
    pub minutes: u32,
    /// Seconds 0-59.
    pub seconds: u32,
    /// Frames within the second.
    pub frames: u32,
    /// `;` (or `.`) before the frames: drop-frame counting.
    pub drop_frame: bool,
}

impl Timecode {
    /// Parse `HH:MM:SS:FF` / `HH:MM:SS;FF` / `HH:MM:SS.FF`; `None` when malformed.
    pub fn parse(s: &str) -> Option<Self> {
        let s = s.trim();
        let b = s.as_bytes();
        if b.len() != 11 || b[2] != b':' || b[5] != b':' {
            return None;
        }
        let drop_frame = match b[8] {
            b':' => false,
            b';' | b'.' | b',' => true,
            _ => return None,
        };
        let num = |i: usize| -> Option<u32> {
            if b[i].is_ascii_digit() && b[i + 1].is_ascii_digit() {
                Some(u32::from(b[i] - b'0') * 10 + u32::from(b[i + 1] - b'0'))
            } else {
                None
            }
        };
        let tc = Self {
            hours: num(0)?,
            minutes: num(3)?,
            seconds: num(6)?,
            frames: num(9)?,
            drop_frame,
        };
        (tc.hours < 24 && tc.minutes < 60 && tc.seconds < 60).then_some(tc)
    }

    /// Frames dropped per minute for drop-frame at `nominal` fps (2 at 30, 4 at 60).
    fn drop_per_minute(nominal: u64) -> u64 {
        (nominal as f64 * 0.066_666).round() as u64
    }

    /// The frame number this timecode names when counting at `rate`; `None` when the frame
    /// field is not below the nominal rate or names a frame drop-frame skips.
    pub fn frame_number(&self, rate: Rational) -> Option<u64> {
        let nominal = rate.nominal();
        if u64::from(self.frames) >= nominal {
            return None;
        }
        let total_minutes = u64::from(self.hours) * 60 + u64::from(self.minutes);
        let base =
            (total_minutes * 60 + u64::from(self.seconds)) * nominal + u64::from(self.frames);
        if !self.drop_frame {
            return Some(base);
        }
        let d = Self::drop_per_minute(nominal);
        if self.seconds == 0 && !self.minutes.is_multiple_of(10) && u64::from(self.frames) < d {
            return None;
        }
        Some(base - d * (total_minutes - total_minutes / 10))
    }

    /// Start time in seconds on the timecode clock: frame number / exact rate.
    pub fn seconds_at(&self, rate: Rational) -> Option<f64> {
        self.frame_number(rate)
            .map(|n| n as f64 * rate.den as f64 / rate.num as f64)
    }

    /// The timecode of frame number `n` at `rate` (drop-frame when `drop_frame`).
    pub fn from_frame_number(n: u64, rate: Rational, drop_frame: bool) -> Self {
        let nominal = rate.nominal();
        let mut n = n;
        if drop_frame {
            let d = Self::drop_per_minute(nominal);
            let per10 = nominal * 600 - 9 * d;
            let per_min = nominal * 60 - d;
            let tens = n / per10;
            let rem = n % per10;
            let extra = if rem < d {
                0
            } else {
                d * ((rem - d) / per_min)
            };
            n += 9 * d * tens + extra;
        }
        let day = nominal * 86_400;
        let n = n % day;
        let secs = n / nominal;
        Self {
            hours: (secs / 3600) as u32,
            minutes: ((secs / 60) % 60) as u32,
            seconds: (secs % 60) as u32,
            frames: (n % nominal) as u32,
            drop_frame,
        }
    }
}

impl std::fmt::Display for Timecode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{:02}:{:02}:{:02}{}{:02}",
            self.hours,
            self.minutes,
            self.seconds,
            if self.drop_frame { ';' } else { ':' },
            self.frames
        )
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    fn r(s: &str) -> Rational {
        Rational::parse(s).unwrap()
    }

    #[test]
    fn non_drop_frame_numbers() {
        let tc = Timecode::parse("19:26:48:04").unwrap();
        assert!(!tc.drop_frame);
        assert_eq!(
            tc.frame_number(r("30000/1001")),
            Some((19 * 3600 + 26 * 60 + 48) * 30 + 4)
        );
        assert_eq!(tc.to_string(), "19:26:48:04");
        assert_eq!(
            tc.frame_number(r("25")),
            Some((19 * 3600 + 26 * 60 + 48) * 25 + 4)
        );
        // Frame field must be below the nominal rate.
        assert_eq!(
            Timecode::parse("00:00:00:29")
                .unwrap()
                .frame_number(r("25")),
            None
        );
        for bad in [
            "1:2:3:4",
            "24:00:00:00",
            "00:60:00:00",
            "00:00:00-00",
            "aa:bb:cc:dd",
            "",
        ] {
            assert!(Timecode::parse(bad).is_none(), "{bad}");
        }
    }

    #[test]
    fn drop_frame_counting() {
        let df = r("30000/1001");
        // 00:01:00;02 is the first frame of minute 1: 1800 - 2 = 1798.
        assert_eq!(
            Timecode::parse("00:01:00;02").unwrap().frame_number(df),
            Some(1800)
        );
        assert_eq!(
            Timecode::parse("00:00:59;29").unwrap().frame_number(df),
            Some(1799)
        );
        assert_eq!(
            Timecode::parse("00:01:00;00").unwrap().frame_number(df),
            None
        );
        // Minute 10 keeps frames 0 and 1: 10 min = 17982 frames.
        assert_eq!(
            Timecode::parse("00:10:00;00").unwrap().frame_number(df),
            Some(17982)
        );
        // One hour of drop-frame is 107892 frames: 1 h of real time within 3.6 ms.
        let h = Timecode::parse("01:00:00;00").unwrap();
        assert_eq!(h.frame_number(df), Some(107_892));
        assert!((h.seconds_at(df).unwrap() - 3600.0).abs() < 0.004);
        // Round trip over a range of frame numbers, 29.97 and 59.94.
        for rate in [df, r("60000/1001")] {
            for n in (0..400_000u64).step_by(997) {
                let tc = Timecode::from_frame_number(n, rate, true);
                assert_eq!(tc.frame_number(rate), Some(n), "{tc} at {rate}");
            }
        }
        let nd = Timecode::from_frame_number(107_892, r("30"), false);
        assert_eq!(nd.to_string(), "00:59:56:12");
    }
}

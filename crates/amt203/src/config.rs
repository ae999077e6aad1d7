//! Configuration of the AMT203-V link (host side, `[encoder.amt203]` in a profile, say) and of
//! the simulated device (plant-sim). Plain data, validated here; the drivers read it.

use serde::{Deserialize, Serialize};

use polyknee_validate::{ConfigError, check_range_u64, relation_error};

/// The AMT203-V as the encoder service drives it.
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Amt203Config {
    /// Chip-select-high gap after each byte, µs. At least 20 (CUI AMT20 datasheet: CUI sample 10 µs,
    /// drivers 20–30 µs; the datasheet's timing figure could not be read).
    pub gap_us: u32,
    /// Most NOPs sent waiting for the echo of `rd_pos` (1..=255; CUI AMT20 datasheet: "≤ 10…100").
    pub max_polls: u32,
    /// Repeats of a whole read after a protocol error (drain again, command again), 0..=10.
    /// Bus errors are not retried.
    pub retries: u32,
    /// Gap between set-zero confirmation polls, µs (libraries wait ~2 ms for the EEPROM).
    pub zero_poll_gap_us: u32,
    /// Most polls for the set-zero confirmation 0x80 (libraries: ≤ 20).
    pub zero_max_polls: u32,
    /// SPI clock, Hz (AMT203 max 1 MHz; CUI sample 500 kHz; lower it on long cables).
    pub speed_hz: u32,
    /// Linux spidev device of the real encoder (SPI mode 0, 8-bit words).
    pub device_path: String,
    /// UDP address of the simulated AMT203 in plant-sim (the `virtual` link), `ip:port`.
    pub virtual_addr: String,
    /// Reply timeout of one byte on the virtual link, ms.
    pub timeout_ms: u32,
}

impl Default for Amt203Config {
    fn default() -> Self {
        Self {
            gap_us: 20,
            max_polls: 20,
            retries: 2,
            zero_poll_gap_us: 2_000,
            zero_max_polls: 20,
            speed_hz: 500_000,
            device_path: "/dev/spidev0.0".to_string(),
            virtual_addr: "127.0.0.1:47203".to_string(),
            timeout_ms: 20,
        }
    }
}

impl Amt203Config {
    /// Checks every field; `prefix` is the dotted section, e.g. `"encoder.amt203"`.
    pub fn validate(&self, prefix: &str) -> Result<(), ConfigError> {
        let p = prefix;
        check_range_u64(p, "gap_us", self.gap_us.into(), 20, 10_000, "us")?;
        check_range_u64(p, "max_polls", self.max_polls.into(), 1, 255, "")?;
        check_range_u64(p, "retries", self.retries.into(), 0, 10, "")?;
        let zero_gap = self.zero_poll_gap_us.into();
        check_range_u64(p, "zero_poll_gap_us", zero_gap, 20, 100_000, "us")?;
        check_range_u64(p, "zero_max_polls", self.zero_max_polls.into(), 1, 255, "")?;
        let speed = self.speed_hz.into();
        check_range_u64(p, "speed_hz", speed, 10_000, 1_000_000, "Hz")?;
        check_range_u64(p, "timeout_ms", self.timeout_ms.into(), 1, 1_000, "ms")?;
        if self.device_path.is_empty() {
            return Err(relation_error(
                p,
                "device_path",
                "\"\"".to_string(),
                "a spidev path such as /dev/spidev0.0",
            ));
        }
        if self.virtual_addr.parse::<std::net::SocketAddr>().is_err() {
            return Err(relation_error(
                p,
                "virtual_addr",
                format!("{:?}", self.virtual_addr),
                "an ip:port such as 127.0.0.1:47203",
            ));
        }
        Ok(())
    }
}

/// The simulated AMT203-V's timing, in exchanges (the device has no clock).
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Amt203DeviceConfig {
    /// Exchanges answering 0xA5 after `rd_pos` before the echo (0 = echo on the next byte).
    pub wait_bytes: u32,
    /// Exchanges answering 0xA5 after `set_zero_point` before 0x80 (the EEPROM write).
    pub zero_wait_bytes: u32,
    /// Exchanges answering 0xA5 (commands ignored) after a power cycle (start-up ≤ 200 ms).
    pub startup_bytes: u32,
}

impl Default for Amt203DeviceConfig {
    fn default() -> Self {
        Self {
            wait_bytes: 1,
            zero_wait_bytes: 2,
            startup_bytes: 0,
        }
    }
}

impl Amt203DeviceConfig {
    /// Checks every field; `prefix` is the dotted section, e.g. `"plant.amt203"`.
    pub fn validate(&self, prefix: &str) -> Result<(), ConfigError> {
        check_range_u64(prefix, "wait_bytes", self.wait_bytes.into(), 0, 1_000, "")?;
        let zero = self.zero_wait_bytes.into();
        check_range_u64(prefix, "zero_wait_bytes", zero, 0, 1_000, "")?;
        let startup = self.startup_bytes.into();
        check_range_u64(prefix, "startup_bytes", startup, 0, 100_000, "")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_errors_name_the_key() {
        assert_eq!(Amt203Config::default().validate("encoder.amt203"), Ok(()));
        assert_eq!(
            Amt203DeviceConfig::default().validate("plant.amt203"),
            Ok(())
        );
        let c = Amt203Config {
            gap_us: 5,
            ..Amt203Config::default()
        };
        let e = c.validate("encoder.amt203").unwrap_err();
        assert_eq!(e.key, "encoder.amt203.gap_us");
        let c = Amt203Config {
            virtual_addr: "localhost".into(),
            ..Amt203Config::default()
        };
        assert_eq!(
            c.validate("encoder.amt203").unwrap_err().key,
            "encoder.amt203.virtual_addr"
        );
    }

    #[test]
    fn toml_fills_defaults_and_rejects_unknown_keys() {
        let c: Amt203Config = toml::from_str("gap_us = 30").unwrap();
        assert_eq!(c.gap_us, 30);
        assert_eq!(c.max_polls, 20);
        assert!(toml::from_str::<Amt203Config>("gap = 30").is_err());
    }
}

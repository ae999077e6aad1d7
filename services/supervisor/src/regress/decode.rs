//! Recorded JSON back into message structs, NaN included.
//!
//! The recorder writes messages with serde_json, which writes a non-finite `f64` (a NaN command
//! of `--inject controller:nan@T`, a NaN estimate) as `null`; serde_json cannot read that `null`
//! back into an `f64`. [`decode`] reads a [`Value`] through [`Lenient`], a deserializer that
//! gives NaN for a `null` where an `f64` is expected and is serde_json's reading everywhere else.
//! Numbers are read exactly (the workspace's serde_json has `float_roundtrip`), so a replayed
//! core sees the very bits the recorded one saw.

use serde::Deserializer;
use serde::de::value::BorrowedStrDeserializer;
use serde::de::{self, DeserializeOwned, DeserializeSeed, Visitor};
use serde_json::{Map, Value};

/// `value` as a `T`, with `null` read as NaN where `T` has an `f64` (or `f32`).
pub fn decode<T: DeserializeOwned>(value: &Value) -> Result<T, serde_json::Error> {
    T::deserialize(Lenient(value))
}

/// A deserializer over a borrowed [`Value`] that reads `null` as NaN for floats.
#[derive(Debug, Clone, Copy)]
pub struct Lenient<'de>(pub &'de Value);

impl<'de> Deserializer<'de> for Lenient<'de> {
    type Error = serde_json::Error;

    fn deserialize_any<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, Self::Error> {
        match self.0 {
            Value::Null => visitor.visit_unit(),
            Value::Bool(b) => visitor.visit_bool(*b),
            Value::Number(n) => {
                if let Some(u) = n.as_u64() {
                    visitor.visit_u64(u)
                } else if let Some(i) = n.as_i64() {
                    visitor.visit_i64(i)
                } else {
                    visitor.visit_f64(n.as_f64().unwrap_or(f64::NAN))
                }
            }
            Value::String(s) => visitor.visit_borrowed_str(s),
            Value::Array(a) => visitor.visit_seq(Seq(a.iter())),
            Value::Object(m) => visitor.visit_map(Fields {
                iter: m.iter(),
                value: None,
            }),
        }
    }

    fn deserialize_f64<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, Self::Error> {
        match self.0 {
            Value::Null => visitor.visit_f64(f64::NAN),
            _ => self.deserialize_any(visitor),
        }
    }

    fn deserialize_f32<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, Self::Error> {
        match self.0 {
            Value::Null => visitor.visit_f32(f32::NAN),
            _ => self.deserialize_any(visitor),
        }
    }

    fn deserialize_option<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, Self::Error> {
        match self.0 {
            Value::Null => visitor.visit_none(),
            _ => visitor.visit_some(self),
        }
    }

    fn deserialize_newtype_struct<V: Visitor<'de>>(
        self,
        _name: &'static str,
        visitor: V,
    ) -> Result<V::Value, Self::Error> {
        visitor.visit_newtype_struct(self)
    }

    serde::forward_to_deserialize_any! {
        bool i8 i16 i32 i64 i128 u8 u16 u32 u64 u128 char str string bytes byte_buf unit
        unit_struct seq tuple tuple_struct map struct enum identifier ignored_any
    }
}

struct Seq<'de>(std::slice::Iter<'de, Value>);

impl<'de> de::SeqAccess<'de> for Seq<'de> {
    type Error = serde_json::Error;

    fn next_element_seed<T: DeserializeSeed<'de>>(
        &mut self,
        seed: T,
    ) -> Result<Option<T::Value>, Self::Error> {
        self.0
            .next()
            .map(|v| seed.deserialize(Lenient(v)))
            .transpose()
    }
}

struct Fields<'de> {
    iter: serde_json::map::Iter<'de>,
    value: Option<&'de Value>,
}

impl<'de> de::MapAccess<'de> for Fields<'de> {
    type Error = serde_json::Error;

    fn next_key_seed<K: DeserializeSeed<'de>>(
        &mut self,
        seed: K,
    ) -> Result<Option<K::Value>, Self::Error> {
        let Some((k, v)) = self.iter.next() else {
            return Ok(None);
        };
        self.value = Some(v);
        let key = BorrowedStrDeserializer::<'de, serde_json::Error>::new(k.as_str());
        seed.deserialize(key).map(Some)
    }

    fn next_value_seed<V: DeserializeSeed<'de>>(
        &mut self,
        seed: V,
    ) -> Result<V::Value, Self::Error> {
        match self.value.take() {
            Some(v) => seed.deserialize(Lenient(v)),
            None => Err(de::Error::custom("a map value without its key")),
        }
    }
}

/// The fields of a JSON object as `(path, value)`, nested objects flattened with `.`
/// (`header.tick`), in the object's order.
pub fn flatten(value: &Value) -> Vec<(String, &Value)> {
    fn walk<'a>(prefix: &str, m: &'a Map<String, Value>, out: &mut Vec<(String, &'a Value)>) {
        for (k, v) in m {
            let path = if prefix.is_empty() {
                k.clone()
            } else {
                format!("{prefix}.{k}")
            };
            match v {
                Value::Object(inner) => walk(&path, inner, out),
                _ => out.push((path, v)),
            }
        }
    }
    let mut out = Vec::new();
    match value {
        Value::Object(m) => walk("", m, &mut out),
        other => out.push((String::new(), other)),
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use polyknee_common::msg::{MotorCommand, MotorState};

    #[test]
    fn null_floats_come_back_as_nan_and_numbers_exactly() {
        let mut cmd = MotorCommand::run(42, f64::NAN);
        cmd.header.seq = 7;
        let v = serde_json::to_value(cmd).unwrap_or_default();
        assert_eq!(v["speed_rpm"], Value::Null, "serde_json writes NaN as null");
        let back: MotorCommand = decode(&v).expect("decodes");
        assert!(back.speed_rpm.is_nan());
        assert_eq!((back.header.tick, back.header.seq), (42, 7));
        // an awkward f64 survives the text round trip bit for bit
        let x = 0.1 + 0.2 + 1e-17 * std::f64::consts::PI;
        let s = MotorState {
            speed_rpm: x,
            ..Default::default()
        };
        let text = serde_json::to_string(&s).unwrap_or_default();
        let parsed: Value = serde_json::from_str(&text).unwrap_or_default();
        let back: MotorState = decode(&parsed).expect("decodes");
        assert_eq!(back.speed_rpm.to_bits(), x.to_bits());
    }

    #[test]
    fn a_missing_field_is_an_error_not_a_default() {
        let v = serde_json::json!({ "header": { "seq": 0, "tick": 1, "stamp_ns": 2 } });
        let e = decode::<MotorCommand>(&v).expect_err("fields missing");
        assert!(e.to_string().contains("missing field"), "{e}");
        let nested = serde_json::json!({ "header": { "tick": 3 }, "mode": 1 });
        let f = flatten(&nested);
        let names: Vec<&str> = f.iter().map(|(p, _)| p.as_str()).collect();
        assert_eq!(names, ["header.tick", "mode"]);
    }
}

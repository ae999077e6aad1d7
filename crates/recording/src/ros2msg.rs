//! The ROS 2 message definition (`ros2msg` schema text) of a recorded type, from its serde
//! `Serialize` impl, so the schema Foxglove reads and the CDR bytes the recorder writes come
//! from one description and cannot disagree.
//!
//! [`definition`] serializes a value of the type into a serializer that writes no data, only
//! the field names and types in declaration order (the order CDR writes them in):
//! `u64` → `uint64`, `u32` → `uint32`, `i32` → `int32`, `f64` → `float64` …, a nested struct
//! → `polyknee/msg/<Name>` with its own definition after a `===…` line and `MSG: …`, a
//! fixed-size array `[T; N]` (serde's tuple) → `T[N]`. Strings, sequences, options and enums
//! are refused: recorded types are fixed-size, as their iceoryx2 payloads are.

use std::fmt;

use serde::ser::{self, Impossible, Serialize};

/// Package of every nested type: `polyknee/msg/<Name>`.
pub const PACKAGE: &str = "polyknee/msg";

/// The separator line between two definitions of one schema.
const SEPARATOR: &str =
    "================================================================================";

/// Why a type has no ROS 2 definition.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Unsupported(pub String);

impl fmt::Display for Unsupported {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "no ros2msg type for {}", self.0)
    }
}

impl std::error::Error for Unsupported {}

impl ser::Error for Unsupported {
    fn custom<T: fmt::Display>(msg: T) -> Self {
        Self(msg.to_string())
    }
}

/// A named ROS 2 schema: the root type's name and the definition text.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Schema {
    /// `polyknee/msg/<Name>` of the root struct.
    pub name: String,
    /// The `ros2msg` text: the root's fields, then every nested type once.
    pub text: String,
}

/// The ROS 2 definition of `value`'s type (values do not matter, only their types).
pub fn definition<T: Serialize>(value: &T) -> Result<Schema, Unsupported> {
    let mut defs = Defs::default();
    let name = value.serialize(TypeOf { defs: &mut defs })?;
    let Some(root) = defs.0.iter().position(|(n, _)| *n == name) else {
        return Err(Unsupported(format!("`{name}`: not a struct")));
    };
    let mut text = defs.0[root].1.clone();
    for (i, (n, body)) in defs.0.iter().enumerate() {
        if i != root {
            text.push_str(&format!("{SEPARATOR}\nMSG: {n}\n{body}"));
        }
    }
    Ok(Schema { name, text })
}

/// Struct definitions seen so far, in the order they completed: (name, field lines).
#[derive(Default)]
struct Defs(Vec<(String, String)>);

/// A serializer whose output is the ROS 2 type name of the value.
struct TypeOf<'a> {
    defs: &'a mut Defs,
}

macro_rules! primitive {
    ($($f:ident: $t:ty => $name:literal),* $(,)?) => {$(
        fn $f(self, _: $t) -> Result<String, Unsupported> {
            Ok($name.to_string())
        }
    )*};
}

macro_rules! refuse {
    ($($f:ident($($t:ty),*)),* $(,)?) => {$(
        fn $f(self, $(_: $t),*) -> Result<String, Unsupported> {
            Err(Unsupported(stringify!($f).trim_start_matches("serialize_").into()))
        }
    )*};
}

impl<'a> ser::Serializer for TypeOf<'a> {
    type Ok = String;
    type Error = Unsupported;
    type SerializeSeq = Impossible<String, Unsupported>;
    type SerializeTuple = Elements<'a>;
    type SerializeTupleStruct = Impossible<String, Unsupported>;
    type SerializeTupleVariant = Impossible<String, Unsupported>;
    type SerializeMap = Impossible<String, Unsupported>;
    type SerializeStruct = Fields<'a>;
    type SerializeStructVariant = Impossible<String, Unsupported>;

    primitive! {
        serialize_bool: bool => "bool",
        serialize_i8: i8 => "int8",
        serialize_i16: i16 => "int16",
        serialize_i32: i32 => "int32",
        serialize_i64: i64 => "int64",
        serialize_u8: u8 => "uint8",
        serialize_u16: u16 => "uint16",
        serialize_u32: u32 => "uint32",
        serialize_u64: u64 => "uint64",
        serialize_f32: f32 => "float32",
        serialize_f64: f64 => "float64",
    }

    refuse! {
        serialize_char(char),
        serialize_str(&str),
        serialize_bytes(&[u8]),
        serialize_none(),
        serialize_unit(),
        serialize_unit_struct(&'static str),
        serialize_unit_variant(&'static str, u32, &'static str),
    }

    fn serialize_some<T: ?Sized + Serialize>(self, _: &T) -> Result<String, Unsupported> {
        Err(Unsupported("option".into()))
    }

    fn serialize_newtype_struct<T: ?Sized + Serialize>(
        self,
        _: &'static str,
        value: &T,
    ) -> Result<String, Unsupported> {
        value.serialize(self)
    }

    fn serialize_newtype_variant<T: ?Sized + Serialize>(
        self,
        name: &'static str,
        _: u32,
        _: &'static str,
        _: &T,
    ) -> Result<String, Unsupported> {
        Err(Unsupported(format!("enum `{name}`")))
    }

    fn serialize_seq(self, _: Option<usize>) -> Result<Self::SerializeSeq, Unsupported> {
        Err(Unsupported("sequence".into()))
    }

    fn serialize_tuple(self, len: usize) -> Result<Elements<'a>, Unsupported> {
        Ok(Elements {
            defs: self.defs,
            len,
            element: None,
        })
    }

    fn serialize_tuple_struct(
        self,
        name: &'static str,
        _: usize,
    ) -> Result<Self::SerializeTupleStruct, Unsupported> {
        Err(Unsupported(format!("tuple struct `{name}`")))
    }

    fn serialize_tuple_variant(
        self,
        name: &'static str,
        _: u32,
        _: &'static str,
        _: usize,
    ) -> Result<Self::SerializeTupleVariant, Unsupported> {
        Err(Unsupported(format!("enum `{name}`")))
    }

    fn serialize_map(self, _: Option<usize>) -> Result<Self::SerializeMap, Unsupported> {
        Err(Unsupported("map".into()))
    }

    fn serialize_struct(self, name: &'static str, _: usize) -> Result<Fields<'a>, Unsupported> {
        Ok(Fields {
            defs: self.defs,
            name,
            lines: String::new(),
        })
    }

    fn serialize_struct_variant(
        self,
        name: &'static str,
        _: u32,
        _: &'static str,
        _: usize,
    ) -> Result<Self::SerializeStructVariant, Unsupported> {
        Err(Unsupported(format!("enum `{name}`")))
    }
}

/// The fields of one struct, as definition lines.
struct Fields<'a> {
    defs: &'a mut Defs,
    name: &'static str,
    lines: String,
}

impl ser::SerializeStruct for Fields<'_> {
    type Ok = String;
    type Error = Unsupported;

    fn serialize_field<T: ?Sized + Serialize>(
        &mut self,
        key: &'static str,
        value: &T,
    ) -> Result<(), Unsupported> {
        let ty = value.serialize(TypeOf {
            defs: &mut *self.defs,
        })?;
        self.lines.push_str(&format!("{ty} {key}\n"));
        Ok(())
    }

    fn skip_field(&mut self, key: &'static str) -> Result<(), Unsupported> {
        Err(Unsupported(format!(
            "`{}.{key}`: a skipped field (CDR has a fixed layout)",
            self.name
        )))
    }

    fn end(self) -> Result<String, Unsupported> {
        let name = format!("{PACKAGE}/{}", self.name);
        if !self.defs.0.iter().any(|(n, _)| *n == name) {
            self.defs.0.push((name.clone(), self.lines));
        }
        Ok(name)
    }
}

/// The elements of a fixed-size array: all of one type.
struct Elements<'a> {
    defs: &'a mut Defs,
    len: usize,
    element: Option<String>,
}

impl ser::SerializeTuple for Elements<'_> {
    type Ok = String;
    type Error = Unsupported;

    fn serialize_element<T: ?Sized + Serialize>(&mut self, value: &T) -> Result<(), Unsupported> {
        let ty = value.serialize(TypeOf {
            defs: &mut *self.defs,
        })?;
        match &self.element {
            Some(t) if *t != ty => Err(Unsupported(format!("array of `{t}` and `{ty}`"))),
            _ => {
                self.element = Some(ty);
                Ok(())
            }
        }
    }

    fn end(self) -> Result<String, Unsupported> {
        match self.element {
            Some(t) => Ok(format!("{t}[{}]", self.len)),
            None => Err(Unsupported("empty array".into())),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use polyknee_common::msg::{EncoderSample, Health};

    #[test]
    fn a_sample_is_its_fields_in_order_with_the_header_once() {
        let s = definition(&EncoderSample::default()).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(s.name, "polyknee/msg/EncoderSample");
        assert_eq!(
            s.text,
            "polyknee/msg/Header header\nuint32 counts\nuint32 status\nfloat64 encoder_deg\n\
             float64 knee_deg\nfloat64 rod_mm\n\
             ================================================================================\n\
             MSG: polyknee/msg/Header\nuint64 seq\nuint64 tick\nuint64 stamp_ns\n"
        );
        let h = definition(&Health::default()).unwrap_or_else(|e| panic!("{e}"));
        assert!(
            h.text.contains("polyknee/msg/InputHealth[2] inputs\n")
                && h.text
                    .contains("MSG: polyknee/msg/InputHealth\nuint32 topic\n")
                && h.text.contains("int32 slack_min_us\n"),
            "{}",
            h.text
        );
        assert_eq!(h.text.matches("MSG: polyknee/msg/Header").count(), 1);
    }

    #[test]
    fn strings_and_skipped_fields_have_no_fixed_layout() {
        #[derive(serde::Serialize)]
        struct Text {
            t: String,
        }
        #[derive(serde::Serialize)]
        struct Skips {
            #[serde(skip_serializing_if = "Option::is_none")]
            x: Option<u32>,
        }
        assert!(definition(&Text { t: "a".into() }).is_err());
        let e = definition(&Skips { x: None }).unwrap_err();
        assert!(e.to_string().contains("skipped"), "{e}");
    }
}

//! Attributes: definitions (`BA_DEF_`, `BA_DEF_REL_`), defaults (`BA_DEF_DEF_`,
//! `BA_DEF_DEF_REL_`) and assignments (`BA_`, `BA_REL_`), and the check, after the
//! whole file is read, that each assignment has a definition and an object.

use std::collections::HashMap;

use super::{PResult, Parser};
use crate::model::*;

impl<'a> Parser<'a> {
    /// `BA_DEF_ [object] "name" type ...;` and `BA_DEF_REL_ relation "name" type ...;`.
    pub(super) fn attribute_definition(&mut self, relation: bool) -> PResult<()> {
        let keyword = if relation { "BA_DEF_REL_" } else { "BA_DEF_" };
        self.skip_ws();
        let object_start = self.pos;
        let object = if self.peek() == Some(b'"') {
            AttributeObject::Network
        } else {
            match (self.word(), relation) {
                ("BU_", false) => AttributeObject::Node,
                ("BO_", false) => AttributeObject::Message,
                ("SG_", false) => AttributeObject::Signal,
                ("EV_", false) => AttributeObject::EnvironmentVariable,
                ("BU_EV_REL_", _) => AttributeObject::NodeEnvironmentVariableRelation,
                ("BU_BO_REL_", _) => AttributeObject::NodeMessageRelation,
                ("BU_SG_REL_", _) => AttributeObject::NodeSignalRelation,
                _ => {
                    let expected = if relation {
                        "BU_EV_REL_, BU_BO_REL_ or BU_SG_REL_ after BA_DEF_REL_"
                    } else {
                        "object type (BU_, BO_, SG_, EV_) or quoted attribute name after BA_DEF_"
                    };
                    return Err(self.error_at(object_start, expected));
                }
            }
        };
        let name = self.string("quoted attribute name")?;
        let kind_start = {
            self.skip_ws();
            self.pos
        };
        let kind = match self.word() {
            "INT" => AttributeKind::Int {
                min: self.integer("minimum")?,
                max: self.integer("maximum")?,
            },
            "HEX" => AttributeKind::Hex {
                min: self.integer("minimum")?,
                max: self.integer("maximum")?,
            },
            "FLOAT" => AttributeKind::Float {
                min: self.float("minimum")?,
                max: self.float("maximum")?,
            },
            "STRING" => AttributeKind::String,
            "ENUM" => {
                let mut values = Vec::new();
                loop {
                    let before = self.pos;
                    self.skip_ws();
                    match self.peek() {
                        Some(b'"') => values.push(self.string("quoted enum value")?),
                        Some(b',') => self.pos += 1,
                        _ => {
                            self.pos = before;
                            break;
                        }
                    }
                }
                AttributeKind::Enum(values)
            }
            _ => {
                return Err(
                    self.error_at(kind_start, "attribute type INT, HEX, FLOAT, STRING or ENUM")
                );
            }
        };
        self.end_statement(keyword)?;
        self.dbc
            .attribute_definitions
            .push(AttributeDefinition { name, object, kind });
        Ok(())
    }

    /// An attribute value: a quoted string, or a number (integer when written
    /// without fraction or exponent).
    fn attribute_literal(&mut self) -> PResult<AttributeValue> {
        self.skip_ws();
        if self.peek() == Some(b'"') {
            return Ok(AttributeValue::String(self.string("attribute value")?));
        }
        if self
            .peek()
            .is_some_and(|b| b.is_ascii_alphabetic() || b == b'_')
        {
            let start = self.pos;
            let word = self.word();
            self.warn(
                start,
                format!("attribute value `{word}` is not quoted; read as the string \"{word}\""),
            );
            return Ok(AttributeValue::String(word.to_string()));
        }
        let save = self.pos;
        let number = self.number_text("attribute value (number or quoted string)")?;
        if number.is_float {
            self.pos = save;
            Ok(AttributeValue::Float(self.float("attribute value")?))
        } else {
            self.pos = save;
            Ok(AttributeValue::Integer(self.integer("attribute value")?))
        }
    }

    pub(super) fn attribute_default(&mut self, relation: bool) -> PResult<()> {
        let keyword = if relation {
            "BA_DEF_DEF_REL_"
        } else {
            "BA_DEF_DEF_"
        };
        let name = self.string("quoted attribute name")?;
        let value = self.attribute_literal()?;
        self.end_statement(keyword)?;
        self.dbc.attribute_defaults.push(AttributeDefault {
            name,
            value,
            relation,
        });
        Ok(())
    }

    /// `BA_ "name" [BU_ n | BO_ id | SG_ id s | EV_ n] value;` and the `BA_REL_` forms.
    pub(super) fn attribute(&mut self, start: usize, relation: bool) -> PResult<()> {
        let keyword = if relation { "BA_REL_" } else { "BA_" };
        let name = self.string("quoted attribute name")?;
        self.skip_ws();
        let object_start = self.pos;
        let target = if !relation && !self.peek().is_some_and(|b| b.is_ascii_alphabetic()) {
            AttributeTarget::Network
        } else {
            match (self.word(), relation) {
                ("BU_", false) => AttributeTarget::Node(self.name("node name")?.to_string()),
                ("BO_", false) => AttributeTarget::Message(MessageId(self.u32("message id")?)),
                ("SG_", false) => {
                    let id = MessageId(self.u32("message id")?);
                    AttributeTarget::Signal(id, self.name("signal name")?.to_string())
                }
                ("EV_", false) => AttributeTarget::EnvironmentVariable(
                    self.name("environment variable name")?.to_string(),
                ),
                ("BU_EV_REL_", true) => {
                    let node = self.name("node name")?.to_string();
                    let env = self.name("environment variable name")?.to_string();
                    AttributeTarget::NodeEnvironmentVariable(node, env)
                }
                ("BU_BO_REL_", true) => {
                    let node = self.name("node name")?.to_string();
                    let id = MessageId(self.u32("message id")?);
                    AttributeTarget::NodeMessage(node, id)
                }
                ("BU_SG_REL_", true) => {
                    let node = self.name("node name")?.to_string();
                    let sg_start = {
                        self.skip_ws();
                        self.pos
                    };
                    if self.word() != "SG_" {
                        return Err(
                            self.error_at(sg_start, "SG_ after the node name in BU_SG_REL_")
                        );
                    }
                    let id = MessageId(self.u32("message id")?);
                    let signal = self.name("signal name")?.to_string();
                    AttributeTarget::NodeSignal(node, id, signal)
                }
                _ => {
                    let expected = if relation {
                        "BU_EV_REL_, BU_BO_REL_ or BU_SG_REL_ after the attribute name"
                    } else {
                        "object (BU_, BO_, SG_, EV_) or value after the attribute name"
                    };
                    return Err(self.error_at(object_start, expected));
                }
            }
        };
        let value = self.attribute_literal()?;
        self.end_statement(keyword)?;
        self.dbc.attributes.push(Attribute {
            name,
            target,
            value,
        });
        self.attribute_positions.push(start);
        Ok(())
    }

    /// Warns about `BA_` assignments to objects that do not exist or to attributes that
    /// have no definition; the assignments are kept so the writer reproduces them.
    pub(super) fn check_attributes(
        &mut self,
        messages: &HashMap<u32, usize>,
        nodes: &HashMap<String, usize>,
        envs: &HashMap<String, usize>,
    ) {
        let defined: HashMap<&str, AttributeObject> = self
            .dbc
            .attribute_definitions
            .iter()
            .map(|d| (d.name.as_str(), d.object))
            .collect();
        let mut found = Vec::new();
        for (i, attribute) in self.dbc.attributes.iter().enumerate() {
            let position = self.attribute_positions.get(i).copied().unwrap_or(0);
            let name = &attribute.name;
            match defined.get(name.as_str()) {
                None => found.push((position, format!("attribute {name} has no BA_DEF_ definition"))),
                Some(object) if *object != target_object(&attribute.target) => found.push((
                    position,
                    format!("attribute {name} is assigned to a different kind of object than its BA_DEF_ declares"),
                )),
                Some(_) => {}
            }
            let missing_message = |id: &MessageId| !messages.contains_key(&id.0);
            let missing_signal = |id: &MessageId, signal: &str| {
                messages
                    .get(&id.0)
                    .and_then(|&i| self.dbc.messages.get(i))
                    .is_none_or(|m| m.signal(signal).is_none())
            };
            let problem = match &attribute.target {
                AttributeTarget::Network => None,
                AttributeTarget::Node(n) => (!nodes.contains_key(n)).then(|| format!("node {n}")),
                AttributeTarget::Message(id) => {
                    missing_message(id).then(|| format!("message {}", id.0))
                }
                AttributeTarget::Signal(id, s) => {
                    missing_signal(id, s).then(|| format!("signal {s} of message {}", id.0))
                }
                AttributeTarget::EnvironmentVariable(e) => {
                    (!envs.contains_key(e)).then(|| format!("environment variable {e}"))
                }
                AttributeTarget::NodeEnvironmentVariable(n, e) => (!nodes.contains_key(n)
                    || !envs.contains_key(e))
                .then(|| format!("node {n} / environment variable {e}")),
                AttributeTarget::NodeMessage(n, id) => (!nodes.contains_key(n)
                    || missing_message(id))
                .then(|| format!("node {n} / message {}", id.0)),
                AttributeTarget::NodeSignal(n, id, s) => (!nodes.contains_key(n)
                    || missing_signal(id, s))
                .then(|| format!("node {n} / signal {s} of message {}", id.0)),
            };
            if let Some(what) = problem {
                found.push((
                    position,
                    format!("attribute {name} is assigned to {what}, which does not exist; kept"),
                ));
            }
        }
        for (position, message) in found {
            self.warn(position, message);
        }
    }
}

/// The object kind an assignment target belongs to.
pub(crate) fn target_object(target: &AttributeTarget) -> AttributeObject {
    match target {
        AttributeTarget::Network => AttributeObject::Network,
        AttributeTarget::Node(_) => AttributeObject::Node,
        AttributeTarget::Message(_) => AttributeObject::Message,
        AttributeTarget::Signal(..) => AttributeObject::Signal,
        AttributeTarget::EnvironmentVariable(_) => AttributeObject::EnvironmentVariable,
        AttributeTarget::NodeEnvironmentVariable(..) => {
            AttributeObject::NodeEnvironmentVariableRelation
        }
        AttributeTarget::NodeMessage(..) => AttributeObject::NodeMessageRelation,
        AttributeTarget::NodeSignal(..) => AttributeObject::NodeSignalRelation,
    }
}

//! Attaching what refers to other objects (comments, value descriptions, value
//! types, extended multiplexing, further senders, data sizes) once the whole file is
//! read, and the layout checks of each message.

use std::collections::HashMap;

use super::Parser;
use crate::layout;
use crate::model::*;

/// A reference to an object that is resolved after the whole file is read.
/// Names only serve the look-up, so they borrow from the text.
pub(super) enum Pending<'a> {
    NodeComment(&'a str, String),
    MessageComment(u32, String),
    SignalComment(u32, &'a str, String),
    EnvComment(&'a str, String),
    SignalValues(u32, &'a str, Vec<ValueDescription>),
    EnvValues(&'a str, Vec<ValueDescription>),
    SignalValueType(u32, &'a str, ValueType),
    ExtendedMux(u32, &'a str, ExtendedMultiplexing),
    Transmitters(u32, Vec<String>),
    EnvDataSize(&'a str, u32),
}

impl<'a> Parser<'a> {
    pub(super) fn resolve(&mut self) {
        let mut message_index: HashMap<u32, usize> =
            HashMap::with_capacity(self.dbc.messages.len());
        let mut found = Vec::new();
        for (i, message) in self.dbc.messages.iter().enumerate() {
            let position = self.message_positions.get(i).map_or(0, |p| p.0);
            // The first message with an id wins, as in `Dbc::message_by_id`.
            if let Some(&first) = message_index.get(&message.id.0) {
                let first_name = self.dbc.messages.get(first).map_or("", |m| m.name.as_str());
                found.push((
                    position,
                    format!(
                        "message id {} of {} is already used by {first_name}; CM_, VAL_, BO_TX_BU_ and the like for this id go to {first_name}",
                        message.id.0, message.name
                    ),
                ));
            } else {
                message_index.insert(message.id.0, i);
            }
        }
        for (i, message) in self.dbc.messages.iter().enumerate() {
            let (position, signal_positions) = match self.message_positions.get(i) {
                Some((p, s)) => (*p, s.as_slice()),
                None => (0, &[][..]),
            };
            layout::check_message(message, position, signal_positions, &mut found);
        }
        for (position, message) in found {
            self.warn(position, message);
        }
        let node_index: HashMap<String, usize> = self
            .dbc
            .nodes
            .iter()
            .enumerate()
            .map(|(i, n)| (n.name.clone(), i))
            .collect();
        let env_index: HashMap<String, usize> = self
            .dbc
            .environment_variables
            .iter()
            .enumerate()
            .map(|(i, e)| (e.name.clone(), i))
            .collect();
        let pending = std::mem::take(&mut self.pending);
        for (position, item) in pending {
            self.attach(position, item, &message_index, &node_index, &env_index);
        }
        self.check_attributes(&message_index, &node_index, &env_index);
    }

    /// The message with DBC id `id` (the first one when several share it).
    fn message_mut(&mut self, index: &HashMap<u32, usize>, id: u32) -> Option<&mut Message> {
        index.get(&id).and_then(|&i| self.dbc.messages.get_mut(i))
    }

    /// The environment variable called `name`.
    fn env_mut(
        &mut self,
        index: &HashMap<String, usize>,
        name: &str,
    ) -> Option<&mut EnvironmentVariable> {
        index
            .get(name)
            .and_then(|&i| self.dbc.environment_variables.get_mut(i))
    }

    fn signal_mut(
        &mut self,
        index: &HashMap<u32, usize>,
        id: u32,
        signal: &str,
    ) -> Result<&mut Signal, String> {
        let Some(message) = self.message_mut(index, id) else {
            return Err(format!("there is no message {id}"));
        };
        let name = message.name.clone();
        message
            .signals
            .iter_mut()
            .find(|s| s.name == signal)
            .ok_or_else(|| format!("message {id} ({name}) has no signal {signal}"))
    }

    /// Warns that `statement` refers to `object`, which does not exist, and is dropped.
    fn dropped(&mut self, position: usize, statement: &str, object: std::fmt::Arguments<'_>) {
        self.warn(
            position,
            format!("{statement} for {object}, which does not exist; dropped"),
        );
    }

    fn attach(
        &mut self,
        position: usize,
        item: Pending,
        messages: &HashMap<u32, usize>,
        nodes: &HashMap<String, usize>,
        envs: &HashMap<String, usize>,
    ) {
        match item {
            Pending::NodeComment(node, text) => match nodes.get(node) {
                Some(&i) => {
                    if let Some(n) = self.dbc.nodes.get_mut(i) {
                        n.comment = Some(text);
                    }
                }
                None => self.warn(
                    position,
                    format!("CM_ BU_ for node {node}, which BU_ does not list; dropped"),
                ),
            },
            Pending::MessageComment(id, text) => match self.message_mut(messages, id) {
                Some(message) => {
                    if message.comment.replace(text).is_some() {
                        let name = message.name.clone();
                        self.warn(
                            position,
                            format!(
                                "message {id} ({name}) has a second comment; the last one is kept"
                            ),
                        );
                    }
                }
                None => self.dropped(position, "CM_", format_args!("message {id}")),
            },
            Pending::SignalComment(id, signal, text) => {
                match self.signal_mut(messages, id, signal) {
                    Ok(s) => s.comment = Some(text),
                    Err(why) => self.warn(position, format!("CM_ SG_ dropped: {why}")),
                }
            }
            Pending::EnvComment(name, text) => match self.env_mut(envs, name) {
                Some(env) => env.comment = Some(text),
                None => self.dropped(
                    position,
                    "CM_ EV_",
                    format_args!("environment variable {name}"),
                ),
            },
            Pending::SignalValues(id, signal, values) => {
                match self.signal_mut(messages, id, signal) {
                    Ok(s) => {
                        let repeated = !s.value_descriptions.is_empty();
                        s.value_descriptions = values;
                        if repeated {
                            self.warn(
                                position,
                                format!("second VAL_ for signal {signal} of message {id}; the last one is kept"),
                            );
                        }
                    }
                    Err(why) => self.warn(position, format!("VAL_ dropped: {why}")),
                }
            }
            Pending::EnvValues(name, values) => match self.env_mut(envs, name) {
                Some(env) => env.value_descriptions = values,
                None => self.dropped(
                    position,
                    "VAL_",
                    format_args!("environment variable {name}"),
                ),
            },
            Pending::SignalValueType(id, signal, value_type) => {
                match self.signal_mut(messages, id, signal) {
                    Ok(s) => {
                        let bits = if value_type == ValueType::Float32 {
                            32
                        } else {
                            64
                        };
                        let size = s.size;
                        s.value_type = value_type;
                        if size != bits {
                            self.warn(
                                position,
                                format!(
                                    "signal {signal} is declared a {bits}-bit float but is {size} bits long"
                                ),
                            );
                        }
                    }
                    Err(why) => self.warn(position, format!("SIG_VALTYPE_ dropped: {why}")),
                }
            }
            Pending::ExtendedMux(id, signal, mux) => match self.signal_mut(messages, id, signal) {
                Ok(s) => s.extended_multiplexing.push(mux),
                Err(why) => self.warn(position, format!("SG_MUL_VAL_ dropped: {why}")),
            },
            Pending::Transmitters(id, senders) => match self.message_mut(messages, id) {
                Some(message) => {
                    for sender in senders {
                        if !message.extra_transmitters.contains(&sender) {
                            message.extra_transmitters.push(sender);
                        }
                    }
                }
                None => self.dropped(position, "BO_TX_BU_", format_args!("message {id}")),
            },
            Pending::EnvDataSize(name, size) => match self.env_mut(envs, name) {
                Some(env) => {
                    env.data_size = Some(size);
                    env.var_type = EnvVarType::Data;
                }
                None => self.dropped(
                    position,
                    "ENVVAR_DATA_",
                    format_args!("environment variable {name}"),
                ),
            },
        }
    }
}

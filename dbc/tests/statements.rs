//! One test per DBC statement form: what the parser makes of it, and which warnings
//! the tolerated oddities produce.

use dbc::*;

fn parse_ok(text: &str) -> Parsed {
    match parse(text, "test.dbc") {
        Ok(parsed) => parsed,
        Err(e) => panic!("parse failed:\n{e}"),
    }
}

/// Parses, and asserts the text raised no warning.
fn parse_clean(text: &str) -> Dbc {
    let parsed = parse_ok(text);
    assert!(
        parsed.warnings.is_empty(),
        "unexpected warnings: {:#?}",
        parsed.warnings
    );
    parsed.dbc
}

fn has_warning(parsed: &Parsed, needle: &str) -> bool {
    parsed.warnings.iter().any(|w| w.message.contains(needle))
}

const HEADER: &str = "VERSION \"1.0\"\n\nNS_ :\n\tCM_\n\tBA_DEF_\n\tSG_MUL_VAL_\n\nBS_:\n\nBU_: ECU1 ECU2 Gateway\n\n";

#[test]
fn header_statements() {
    let dbc = parse_clean(HEADER);
    assert_eq!(dbc.version.as_deref(), Some("1.0"));
    assert_eq!(dbc.new_symbols, ["CM_", "BA_DEF_", "SG_MUL_VAL_"]);
    assert_eq!(dbc.bit_timing, None);
    let names: Vec<&str> = dbc.nodes.iter().map(|n| n.name.as_str()).collect();
    assert_eq!(names, ["ECU1", "ECU2", "Gateway"]);
}

#[test]
fn nodes_over_several_lines() {
    let dbc = parse_clean("BU_:\n\tA\n\tB\n\nBO_ 1 M: 8 A\n");
    let names: Vec<&str> = dbc.nodes.iter().map(|n| n.name.as_str()).collect();
    assert_eq!(names, ["A", "B"]);
    assert_eq!(dbc.messages.len(), 1);
}

#[test]
fn bit_timing_forms() {
    let dbc = parse_clean("BS_: 500000\nBU_: A\n");
    assert_eq!(
        dbc.bit_timing,
        Some(BitTiming {
            baudrate: 500000,
            btr1: 0,
            btr2: 0
        })
    );
    assert_eq!(dbc.baudrate(), Some(500000));
    let dbc = parse_clean("BS_: 250000 : 12,34\n");
    assert_eq!(
        dbc.bit_timing,
        Some(BitTiming {
            baudrate: 250000,
            btr1: 12,
            btr2: 34
        })
    );
}

#[test]
fn value_tables() {
    let dbc = parse_clean("VAL_TABLE_ Gear 0 \"P\" 1 \"R\" -1 \"invalid\" ;\n");
    assert_eq!(dbc.value_tables.len(), 1);
    let table = &dbc.value_tables[0];
    assert_eq!(table.name, "Gear");
    assert_eq!(table.values.len(), 3);
    assert_eq!(table.values[2].value, -1);
    assert_eq!(table.values[1].description, "R");
}

const MESSAGE: &str = "BO_ 100 Engine: 8 ECU1
 SG_ Speed : 0|16@1+ (0.01,0) [0|655.35] \"km/h\" ECU2,Gateway
 SG_ Temp : 23|8@0- (1,-40) [-40|215] \"degC\" ECU2
";

#[test]
fn message_and_signals() {
    let dbc = parse_clean(MESSAGE);
    let m = &dbc.messages[0];
    assert_eq!(m.id, MessageId(100));
    assert!(!m.id.is_extended());
    assert_eq!(m.name, "Engine");
    assert_eq!(m.size, 8);
    assert_eq!(m.transmitter, "ECU1");
    let speed = m.signal("Speed").expect("Speed");
    assert_eq!(speed.start_bit, 0);
    assert_eq!(speed.size, 16);
    assert_eq!(speed.byte_order, ByteOrder::LittleEndian);
    assert_eq!(speed.value_type, ValueType::Unsigned);
    assert_eq!(speed.factor, 0.01);
    assert_eq!(speed.max, 655.35);
    assert_eq!(speed.unit, "km/h");
    assert_eq!(speed.receivers, ["ECU2", "Gateway"]);
    let temp = m.signal("Temp").expect("Temp");
    assert_eq!(temp.byte_order, ByteOrder::BigEndian);
    assert_eq!(temp.value_type, ValueType::Signed);
    assert_eq!(temp.offset, -40.0);
    assert_eq!(
        dbc.signal_receivers(MessageId(100), "Speed"),
        ["ECU2", "Gateway"]
    );
}

#[test]
fn extended_id_uses_bit_31() {
    let dbc = parse_clean(
        "BO_ 2566844926 J1939: 8 Vector__XXX\n SG_ S : 0|8@1+ (1,0) [0|0] \"\" Vector__XXX\n",
    );
    let m = &dbc.messages[0];
    assert!(m.id.is_extended());
    assert_eq!(m.id.id(), 2566844926 - 0x8000_0000);
    assert_eq!(dbc.frame_format(m.id), FrameFormat::ExtendedCan);
    assert!(dbc.message_senders(m.id).is_empty());
    assert!(dbc.signal_receivers(m.id, "S").is_empty());
}

#[test]
fn every_multiplexer_form() {
    let dbc = parse_clean(
        "BO_ 200 Mux: 8 ECU1
 SG_ Switch M : 0|8@1+ (1,0) [0|255] \"\" ECU2
 SG_ A m0 : 8|8@1+ (1,0) [0|0] \"\" ECU2
 SG_ B m1 : 8|16@1+ (1,0) [0|0] \"\" ECU2
 SG_ Sub m2M : 8|4@1+ (1,0) [0|0] \"\" ECU2
 SG_ C m12 : 16|8@1+ (1,0) [0|0] \"\" ECU2
 SG_ Plain : 56|8@1+ (1,0) [0|0] \"\" ECU2
",
    );
    let m = &dbc.messages[0];
    let mux = |name: &str| m.signal(name).expect(name).multiplexing;
    assert_eq!(mux("Switch"), Multiplexing::Multiplexor);
    assert_eq!(mux("A"), Multiplexing::Multiplexed(0));
    assert_eq!(mux("B"), Multiplexing::Multiplexed(1));
    assert_eq!(mux("Sub"), Multiplexing::MultiplexedMultiplexor(2));
    assert_eq!(mux("C"), Multiplexing::Multiplexed(12));
    assert_eq!(mux("Plain"), Multiplexing::None);
}

#[test]
fn extended_multiplexing_and_value_types() {
    let text = format!(
        "{MESSAGE}BO_ 200 Mux: 8 ECU1
 SG_ Switch M : 0|8@1+ (1,0) [0|255] \"\" ECU2
 SG_ Sub m2M : 8|4@1+ (1,0) [0|0] \"\" ECU2
 SG_ Deep m3 : 16|32@1- (1,0) [0|0] \"\" ECU2
 SG_ Wide : 0|64@1- (1,0) [0|0] \"\" ECU2
SIG_VALTYPE_ 200 Deep : 1;
SIG_VALTYPE_ 200 Wide : 2;
SG_MUL_VAL_ 200 Sub Switch 2-2, 4-6;
SG_MUL_VAL_ 200 Deep Sub 3-3;
"
    );
    let parsed = parse_ok(&text);
    let m = parsed
        .dbc
        .message_by_id(MessageId(200))
        .expect("message 200");
    assert_eq!(m.signal("Deep").unwrap().value_type, ValueType::Float32);
    assert_eq!(m.signal("Wide").unwrap().value_type, ValueType::Float64);
    assert_eq!(
        m.signal("Sub").unwrap().extended_multiplexing,
        [ExtendedMultiplexing {
            switch: "Switch".into(),
            ranges: vec![(2, 2), (4, 6)]
        }]
    );
    assert_eq!(
        m.signal("Deep").unwrap().extended_multiplexing[0].switch,
        "Sub"
    );
    // Wide covers every bit, so it overlaps the switch; that is the only oddity.
    assert!(has_warning(&parsed, "signal Wide overlaps signal Switch"));
}

#[test]
fn float_value_type_with_wrong_size_warns() {
    let parsed = parse_ok(&format!("{MESSAGE}SIG_VALTYPE_ 100 Speed : 1;\n"));
    assert!(has_warning(
        &parsed,
        "signal Speed is declared a 32-bit float but is 16 bits long"
    ));
}

#[test]
fn transmitters_and_senders() {
    let dbc = parse_clean(&format!("{HEADER}{MESSAGE}BO_TX_BU_ 100 : ECU2,Gateway;\n"));
    let m = dbc.message_by_id(MessageId(100)).unwrap();
    assert_eq!(m.extra_transmitters, ["ECU2", "Gateway"]);
    assert_eq!(
        dbc.message_senders(MessageId(100)),
        ["ECU1", "ECU2", "Gateway"]
    );
}

#[test]
fn comments_in_every_form() {
    let text = format!(
        "{HEADER}{MESSAGE}EV_ Env1: 0 [0|100] \"\" 0 1 DUMMY_NODE_VECTOR0 Vector__XXX;
CM_ \"network\nsecond line\";
CM_ BU_ ECU1 \"the engine ECU\";
CM_ BO_ 100 \"engine data\";
CM_ SG_ 100 Speed \"says \\\"fast\\\"\nover two lines\";
CM_ EV_ Env1 \"an env var\";
"
    );
    let dbc = parse_clean(&text);
    assert_eq!(dbc.comment.as_deref(), Some("network\nsecond line"));
    assert_eq!(
        dbc.node("ECU1").unwrap().comment.as_deref(),
        Some("the engine ECU")
    );
    let m = dbc.message_by_id(MessageId(100)).unwrap();
    assert_eq!(m.comment.as_deref(), Some("engine data"));
    assert_eq!(
        m.signal("Speed").unwrap().comment.as_deref(),
        Some("says \"fast\"\nover two lines")
    );
    assert_eq!(
        dbc.environment_variables[0].comment.as_deref(),
        Some("an env var")
    );
}

#[test]
fn comment_on_signal_without_signal_name_warns() {
    let parsed = parse_ok(&format!("{MESSAGE}CM_ SG_ 100 \"about the message\";\n"));
    assert!(has_warning(&parsed, "CM_ SG_ 100 has no signal name"));
    assert_eq!(parsed.warnings[0].line, 4);
    assert_eq!(parsed.warnings[0].column, 1);
    let m = &parsed.dbc.messages[0];
    assert_eq!(m.comment.as_deref(), Some("about the message"));
}

#[test]
fn comment_without_semicolon_before_next_statement_warns() {
    let parsed = parse_ok("CM_ \"Front target\"\nBO_ 1 M: 8 A\n");
    assert!(has_warning(&parsed, "CM_ statement is not closed by ';'"));
    assert_eq!(parsed.dbc.messages.len(), 1);
    assert_eq!(parsed.dbc.comment.as_deref(), Some("Front target"));
}

#[test]
fn attribute_definitions_defaults_and_values() {
    let text = format!(
        "{HEADER}{MESSAGE}
BA_DEF_ \"BusType\" STRING ;
BA_DEF_ BU_ \"NodeLayer\" INT 0 255;
BA_DEF_ BO_ \"GenMsgCycleTime\" INT 0 65535;
BA_DEF_ BO_ \"GenMsgSendType\" ENUM \"Cyclic\",\"Event\",\"IfActive\";
BA_DEF_ BO_ \"VFrameFormat\" ENUM \"StandardCAN\",\"ExtendedCAN\",\"reserved\",\"J1939PG\",\"StandardCAN_FD\",\"ExtendedCAN_FD\";
BA_DEF_ SG_ \"GenSigStartValue\" FLOAT -1e9 1e9;
BA_DEF_ EV_ \"EnvFlag\" HEX 0 15;
BA_DEF_ \"Baudrate\" INT 0 1000000;
BA_DEF_DEF_ \"BusType\" \"CAN\";
BA_DEF_DEF_ \"GenMsgCycleTime\" 0;
BA_DEF_DEF_ \"GenMsgSendType\" \"Event\";
BA_DEF_DEF_ \"VFrameFormat\" \"StandardCAN\";
BA_DEF_DEF_ \"GenSigStartValue\" 0;
BA_DEF_DEF_ \"Baudrate\" 500000;
BA_ \"BusType\" \"CAN FD\";
BA_ \"NodeLayer\" BU_ ECU1 3;
BA_ \"GenMsgCycleTime\" BO_ 100 20;
BA_ \"GenMsgSendType\" BO_ 100 0;
BA_ \"VFrameFormat\" BO_ 100 4;
BA_ \"GenSigStartValue\" SG_ 100 Speed 12.5;
"
    );
    let dbc = parse_clean(&text);
    assert_eq!(dbc.attribute_definitions.len(), 8);
    assert_eq!(
        dbc.attribute_definition("GenSigStartValue").unwrap().kind,
        AttributeKind::Float {
            min: -1e9,
            max: 1e9
        }
    );
    assert_eq!(
        dbc.attribute_definition("EnvFlag").unwrap().kind,
        AttributeKind::Hex { min: 0, max: 15 }
    );
    let id = MessageId(100);
    assert_eq!(dbc.message_cycle_time(id), Some(20));
    assert_eq!(dbc.message_send_type(id).as_deref(), Some("Cyclic"));
    assert_eq!(dbc.frame_format(id), FrameFormat::StandardCanFd);
    assert_eq!(dbc.signal_start_value(id, "Speed"), Some(12.5));
    // Temp has no assignment: the default applies.
    assert_eq!(dbc.signal_start_value(id, "Temp"), Some(0.0));
    assert_eq!(dbc.baudrate(), Some(500000));
    assert_eq!(
        dbc.attribute_value("BusType", &AttributeTarget::Network),
        Some(&AttributeValue::String("CAN FD".into()))
    );
    assert_eq!(
        dbc.attribute_value("NodeLayer", &AttributeTarget::Node("ECU1".into())),
        Some(&AttributeValue::Integer(3))
    );
    // A message attribute's default does not apply to a node.
    assert_eq!(
        dbc.attribute_value("GenMsgCycleTime", &AttributeTarget::Node("ECU1".into())),
        None
    );
}

#[test]
fn defaults_resolve_when_nothing_is_assigned() {
    let text = format!(
        "{MESSAGE}BA_DEF_ BO_ \"GenMsgCycleTime\" INT 0 65535;
BA_DEF_ BO_ \"GenMsgSendType\" ENUM \"Cyclic\",\"Event\";
BA_DEF_DEF_ \"GenMsgCycleTime\" 100;
BA_DEF_DEF_ \"GenMsgSendType\" \"Event\";
"
    );
    let dbc = parse_clean(&text);
    assert_eq!(dbc.message_cycle_time(MessageId(100)), Some(100));
    assert_eq!(
        dbc.message_send_type(MessageId(100)).as_deref(),
        Some("Event")
    );
    assert_eq!(dbc.frame_format(MessageId(100)), FrameFormat::StandardCan);
    assert_eq!(dbc.baudrate(), None);
}

#[test]
fn relation_attributes() {
    let text = format!(
        "{HEADER}{MESSAGE}EV_ Env1: 1 [0|1.5] \"V\" 0.5 7 DUMMY_NODE_VECTOR1 ECU1,ECU2;
BA_DEF_REL_ BU_SG_REL_ \"GenSigTimeoutTime\" INT 0 65535;
BA_DEF_REL_ BU_BO_REL_ \"MsgRel\" FLOAT 0 1;
BA_DEF_REL_ BU_EV_REL_ \"EvRel\" STRING;
BA_DEF_DEF_REL_ \"GenSigTimeoutTime\" 0;
BA_REL_ \"GenSigTimeoutTime\" BU_SG_REL_ ECU2 SG_ 100 Speed 500;
BA_REL_ \"MsgRel\" BU_BO_REL_ ECU1 100 0.5;
BA_REL_ \"EvRel\" BU_EV_REL_ ECU1 Env1 \"x\";
"
    );
    let dbc = parse_clean(&text);
    let objects: Vec<AttributeObject> =
        dbc.attribute_definitions.iter().map(|d| d.object).collect();
    assert_eq!(
        objects,
        [
            AttributeObject::NodeSignalRelation,
            AttributeObject::NodeMessageRelation,
            AttributeObject::NodeEnvironmentVariableRelation
        ]
    );
    assert!(dbc.attribute_defaults[0].relation);
    let signal_target = AttributeTarget::NodeSignal("ECU2".into(), MessageId(100), "Speed".into());
    assert_eq!(
        dbc.attribute_value("GenSigTimeoutTime", &signal_target),
        Some(&AttributeValue::Integer(500))
    );
    let other = AttributeTarget::NodeSignal("ECU1".into(), MessageId(100), "Speed".into());
    assert_eq!(
        dbc.attribute_value("GenSigTimeoutTime", &other),
        Some(&AttributeValue::Integer(0))
    );
    assert_eq!(
        dbc.attribute_value(
            "MsgRel",
            &AttributeTarget::NodeMessage("ECU1".into(), MessageId(100))
        ),
        Some(&AttributeValue::Float(0.5))
    );
    assert_eq!(
        dbc.attribute_value(
            "EvRel",
            &AttributeTarget::NodeEnvironmentVariable("ECU1".into(), "Env1".into())
        ),
        Some(&AttributeValue::String("x".into()))
    );
    let env = &dbc.environment_variables[0];
    assert_eq!(env.var_type, EnvVarType::Float);
    assert_eq!((env.min, env.max, env.initial, env.id), (0.0, 1.5, 0.5, 7));
    assert_eq!(env.access_nodes, ["ECU1", "ECU2"]);
}

#[test]
fn value_descriptions_for_signals_and_env_vars() {
    let text = format!(
        "{MESSAGE}EV_ Env1: 0 [0|3] \"\" 0 1 DUMMY_NODE_VECTOR0 Vector__XXX;
ENVVAR_DATA_ Env1: 4;
VAL_ 100 Temp 0 \"cold\" 1 \"warm\" ;
VAL_ Env1 0 \"off\" 1 \"on\";
"
    );
    let dbc = parse_clean(&text);
    let temp = dbc.messages[0].signal("Temp").unwrap();
    assert_eq!(temp.value_descriptions.len(), 2);
    assert_eq!(temp.value_descriptions[1].description, "warm");
    let env = &dbc.environment_variables[0];
    assert_eq!(env.value_descriptions[1].description, "on");
    assert_eq!(env.data_size, Some(4));
    assert_eq!(env.var_type, EnvVarType::Data);
}

#[test]
fn value_descriptions_for_missing_signal_warn() {
    let parsed = parse_ok(&format!(
        "{MESSAGE}VAL_ 100 Nope 0 \"x\";\nVAL_ 999 Speed 0 \"y\";\n"
    ));
    assert!(has_warning(
        &parsed,
        "VAL_ dropped: message 100 (Engine) has no signal Nope"
    ));
    assert!(has_warning(
        &parsed,
        "VAL_ dropped: there is no message 999"
    ));
    assert_eq!(parsed.warnings[0].line, 4);
    assert_eq!(parsed.warnings[1].line, 5);
}

#[test]
fn signal_groups_and_signal_types() {
    let text = format!(
        "{MESSAGE}SGTYPE_ Temperature : 8@0- (1,-40) [-40|215] \"degC\" 0, TempTable;
SIG_GROUP_ 100 Both 1 : Speed Temp;
"
    );
    let dbc = parse_clean(&text);
    assert_eq!(dbc.signal_groups[0].signals, ["Speed", "Temp"]);
    assert_eq!(dbc.signal_groups[0].message, MessageId(100));
    let t = &dbc.signal_types[0];
    assert_eq!(
        (t.size, t.offset, t.value_table.as_str()),
        (8, -40.0, "TempTable")
    );
}

#[test]
fn numbers_without_leading_digit_warn() {
    let parsed = parse_ok("BO_ 1 M: 8 A\n SG_ S : 4|13@0+ (.25,-500) [-500|1547.5] \"Nm\" X\n");
    let s = &parsed.dbc.messages[0].signals[0];
    assert_eq!(s.factor, 0.25);
    assert!(has_warning(
        &parsed,
        "number `.25` has no digit before the decimal point"
    ));
    assert_eq!(
        (parsed.warnings[0].line, parsed.warnings[0].column),
        (2, 19)
    );
}

#[test]
fn names_starting_with_a_digit_warn() {
    let parsed =
        parse_ok("BO_ 1275 2017_5: 8 XXX\n SG_ 0_COUNTER : 35|4@0+ (1,0) [0|15] \"\" XXX\n");
    assert_eq!(parsed.dbc.messages[0].name, "2017_5");
    assert_eq!(parsed.dbc.messages[0].signals[0].name, "0_COUNTER");
    assert!(has_warning(
        &parsed,
        "message name `2017_5` starts with a digit"
    ));
    assert!(has_warning(
        &parsed,
        "signal name `0_COUNTER` starts with a digit"
    ));
}

#[test]
fn standard_id_above_11_bits_is_kept_and_warned() {
    let parsed = parse_ok("BO_ 103596083 BSM_LEFT: 8 XXX\n");
    let m = &parsed.dbc.messages[0];
    assert_eq!(m.id.raw(), 103596083);
    assert!(!m.id.is_extended());
    assert!(has_warning(
        &parsed,
        "standard id 0x62CC033 is above 0x7FF (11 bits) and lacks the extended flag"
    ));
    assert_eq!(parsed.dbc.frame_format(m.id), FrameFormat::ExtendedCan);
}

#[test]
fn overlapping_and_oversized_signals_warn() {
    let parsed = parse_ok(
        "BO_ 1 M: 2 A
 SG_ A : 0|8@1+ (1,0) [0|0] \"\" X
 SG_ B : 4|8@1+ (1,0) [0|0] \"\" X
 SG_ C : 12|8@1+ (1,0) [0|0] \"\" X
 SG_ D : 1|2@0+ (1,0) [0|0] \"\" X
",
    );
    assert!(has_warning(
        &parsed,
        "signal B overlaps signal A in message M"
    ));
    assert!(has_warning(
        &parsed,
        "signal C (start bit 12, 8 bits) does not fit in the 2 bytes of message M"
    ));
    // Motorola 1|2 covers bits 1 and 0: inside A only.
    assert!(has_warning(&parsed, "signal D overlaps signal A"));
    assert!(!has_warning(&parsed, "signal D overlaps signal B"));
}

#[test]
fn multiplexed_signals_may_share_bits() {
    let dbc = parse_clean(
        "BO_ 1 M: 8 A
 SG_ S M : 0|8@1+ (1,0) [0|0] \"\" X
 SG_ A m0 : 8|8@1+ (1,0) [0|0] \"\" X
 SG_ B m1 : 8|8@1+ (1,0) [0|0] \"\" X
",
    );
    assert_eq!(dbc.messages[0].signals.len(), 3);
    let parsed = parse_ok(
        "BO_ 1 M: 8 A
 SG_ S M : 0|8@1+ (1,0) [0|0] \"\" X
 SG_ A m0 : 8|8@1+ (1,0) [0|0] \"\" X
 SG_ B m0 : 8|8@1+ (1,0) [0|0] \"\" X
",
    );
    assert!(has_warning(&parsed, "signal B overlaps signal A"));
}

#[test]
fn unknown_and_unsupported_statements_are_skipped_with_a_warning() {
    let parsed = parse_ok(
        "CAT_DEF_ 1 cat 0;\nFILTER 0 \"a;b\" ;\nFOO bar baz\nBO_ 1 M: 8 A\nBA_DEF_SGTYPE_ \"x\" INT 0 1;\n",
    );
    assert_eq!(parsed.dbc.messages.len(), 1);
    assert!(has_warning(&parsed, "statement CAT_DEF_ is not supported"));
    assert!(has_warning(&parsed, "statement FILTER is not supported"));
    assert!(has_warning(&parsed, "statement FOO is not a known keyword"));
    assert!(has_warning(
        &parsed,
        "statement BA_DEF_SGTYPE_ is not supported"
    ));
    let lines: Vec<u32> = parsed.warnings.iter().map(|w| w.line).collect();
    assert_eq!(lines, [1, 2, 3, 5]);
}

#[test]
fn several_network_comments_are_joined() {
    let parsed = parse_ok("CM_ \"IMPORT a.dbc\";\nCM_ \"IMPORT b.dbc\";\n");
    assert_eq!(
        parsed.dbc.comment.as_deref(),
        Some("IMPORT a.dbc\nIMPORT b.dbc")
    );
    assert!(has_warning(&parsed, "another network comment"));
}

#[test]
fn lone_m_indicator_is_read_as_multiplexor() {
    let parsed = parse_ok("BO_ 1 M: 8 A\n SG_ S m : 0|2@1+ (1,0) [0|3] \"\" X\n");
    assert_eq!(
        parsed.dbc.messages[0].signals[0].multiplexing,
        Multiplexing::Multiplexor
    );
    assert!(has_warning(&parsed, "indicator `m` without a value"));
}

#[test]
fn crlf_line_ends_and_bom_free_text() {
    let dbc = parse_clean("BU_: A B\r\n\r\nBO_ 1 M: 8 A\r\n SG_ S : 0|8@1+ (1,0) [0|0] \"\" B\r\n");
    assert_eq!(dbc.nodes.len(), 2);
    assert_eq!(dbc.messages[0].signals[0].receivers, ["B"]);
}

#[test]
fn warning_display_names_file_line_column_and_points_at_the_text() {
    let parsed = parse_ok("BO_ 1 M: 8 A\n SG_ S : 0|8@1+ (.5,0) [0|0] \"\" X\n");
    let shown = parsed.warnings[0].to_string();
    assert_eq!(
        shown,
        "test.dbc:2:18: warning: number `.5` has no digit before the decimal point; read as 0.5\n  |  SG_ S : 0|8@1+ (.5,0) [0|0] \"\" X\n  |                  ^"
    );
}

#[test]
fn load_reads_cp1252_with_a_warning() {
    let dir = std::env::temp_dir().join(format!("dbc-load-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("latin.dbc");
    // 0xB0 is '°' in cp1252 and invalid as UTF-8 here.
    std::fs::write(
        &path,
        b"BO_ 1 M: 8 A\n SG_ T : 0|8@1+ (1,0) [0|0] \"\xB0C\" X\n",
    )
    .unwrap();
    let parsed = load(&path).expect("loads");
    assert_eq!(parsed.dbc.messages[0].signals[0].unit, "°C");
    assert!(parsed.warnings[0].message.contains("Windows-1252"));
    assert_eq!(
        (parsed.warnings[0].line, parsed.warnings[0].column),
        (2, 30)
    );
    let bom = dir.join("bom.dbc");
    std::fs::write(&bom, b"\xEF\xBB\xBFVERSION \"x\"\n").unwrap();
    let parsed = load(&bom).expect("loads");
    assert_eq!(parsed.dbc.version.as_deref(), Some("x"));
    assert!(parsed.warnings.is_empty());
    // Bytes that happen to be valid UTF-8 before the bad one still count one
    // character each in cp1252: "Ã©" (C3 A9) is two characters, then 0xB0.
    let mixed = dir.join("mixed.dbc");
    std::fs::write(&mixed, b"CM_ \"\xC3\xA9 \xB0\";\n").unwrap();
    let parsed = load(&mixed).expect("loads");
    assert_eq!(parsed.dbc.comment.as_deref(), Some("Ã© °"));
    assert_eq!((parsed.warnings[0].line, parsed.warnings[0].column), (1, 9));
    // UTF-16 with a byte order mark.
    let utf16 = dir.join("utf16.dbc");
    let mut bytes = vec![0xFF, 0xFE];
    for unit in "VERSION \"ü\"\n".encode_utf16() {
        bytes.extend(unit.to_le_bytes());
    }
    std::fs::write(&utf16, bytes).unwrap();
    let parsed = load(&utf16).expect("loads");
    assert_eq!(parsed.dbc.version.as_deref(), Some("ü"));
    assert!(
        parsed.warnings[0].message.contains("UTF-16LE"),
        "{:?}",
        parsed.warnings
    );
    let missing = load(&dir.join("missing.dbc")).unwrap_err();
    assert!(missing.to_string().contains("missing.dbc"), "{missing}");
    // The OS reason is in the message once, and not again as a source (a cause chain
    // printed in full would say it twice).
    assert!(missing.to_string().contains("(os error 2)"), "{missing}");
    assert!(std::error::Error::source(&missing).is_none());
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn vector_independent_signal_message_is_not_checked() {
    let dbc = parse_clean(
        "BO_ 3221225472 VECTOR__INDEPENDENT_SIG_MSG: 0 Vector__XXX\n SG_ Loose : 0|8@1+ (1,0) [0|0] \"\" Vector__XXX\n",
    );
    assert_eq!(dbc.messages[0].signals[0].name, "Loose");
}

#[test]
fn frame_format_follows_the_id_when_the_default_says_standard() {
    let text = "BO_ 2147484672 Ext: 8 A
BO_ 2147484673 ExtFd: 64 A
BO_ 1 Std: 8 A
BO_ 2 StdAsExt: 8 A
BA_DEF_ BO_ \"VFrameFormat\" ENUM \"StandardCAN\",\"ExtendedCAN\",\"reserved\",\"J1939PG\",\"StandardCAN_FD\",\"ExtendedCAN_FD\";
BA_DEF_DEF_ \"VFrameFormat\" \"StandardCAN\";
BA_ \"VFrameFormat\" BO_ 2147484673 4;
BA_ \"VFrameFormat\" BO_ 2 1;
";
    let dbc = parse_clean(text);
    assert_eq!(
        dbc.frame_format(MessageId(2147484672)),
        FrameFormat::ExtendedCan
    );
    assert_eq!(
        dbc.frame_format(MessageId(2147484673)),
        FrameFormat::ExtendedCanFd
    );
    assert_eq!(dbc.frame_format(MessageId(1)), FrameFormat::StandardCan);
    // An explicit ExtendedCAN on a small id is believed.
    assert_eq!(dbc.frame_format(MessageId(2)), FrameFormat::ExtendedCan);
    assert!(FrameFormat::ExtendedCanFd.is_fd() && FrameFormat::ExtendedCanFd.is_extended());
    assert_eq!(FrameFormat::J1939Pg.dbc_name(), "J1939PG");
}

#[test]
fn e2e_data_id_is_a_whole_number_in_16_bits() {
    let text = "BO_ 1 Given: 8 A
BO_ 2 Default: 8 A
BO_ 3 Negative: 8 A
BO_ 4 TooLarge: 8 A
BO_ 5 Fraction: 8 A
BO_ 6 Float: 8 A
BO_ 7 Repeated: 8 A
BO_ 8 Text: 8 A
BO_ 9 Largest: 8 A
BA_DEF_ BO_ \"E2EDataID\" INT 0 65535;
BA_DEF_DEF_ \"E2EDataID\" 7;
BA_ \"E2EDataID\" BO_ 1 304;
BA_ \"E2EDataID\" BO_ 3 -1;
BA_ \"E2EDataID\" BO_ 4 65536;
BA_ \"E2EDataID\" BO_ 5 304.5;
BA_ \"E2EDataID\" BO_ 6 304.0;
BA_ \"E2EDataID\" BO_ 7 1;
BA_ \"E2EDataID\" BO_ 7 2;
BA_ \"E2EDataID\" BO_ 8 \"12\";
BA_ \"E2EDataID\" BO_ 9 65535;
";
    let dbc = parse_clean(text);
    let index = dbc.attribute_index();
    let expected = [
        (1, Some(304)),
        (2, Some(7)),
        (3, None),
        (4, None),
        (5, None),
        (6, Some(304)),
        (7, Some(2)),
        (8, Some(12)),
        (9, Some(65535)),
    ];
    for (id, data_id) in expected {
        assert_eq!(dbc.e2e_data_id(MessageId(id)), data_id, "message {id}");
        assert_eq!(index.e2e_data_id(MessageId(id)), data_id, "message {id}");
    }
    // Without a default, a message without the attribute has none.
    let dbc = parse_clean("BO_ 1 M: 8 A\nBA_DEF_ BO_ \"E2EDataID\" INT 0 65535;\n");
    assert_eq!(dbc.e2e_data_id(MessageId(1)), None);
}

#[test]
fn old_ev_data_spelling_is_read() {
    let dbc =
        parse_clean("EV_ E: 0 [0|1] \"\" 0 1 DUMMY_NODE_VECTOR0 Vector__XXX;\nEV_DATA_ E: 2;\n");
    assert_eq!(dbc.environment_variables[0].data_size, Some(2));
}

#[test]
fn repeated_signal_names_warn_at_the_repeat() {
    let parsed = parse_ok(
        "BO_ 1 M: 8 A\n SG_ S : 0|8@1+ (1,0) [0|0] \"\" X\n SG_ T : 8|8@1+ (1,0) [0|0] \"\" X\n SG_ S : 16|8@1+ (1,0) [0|0] \"\" X\n",
    );
    assert!(has_warning(&parsed, "signal S appears twice in message M"));
    assert_eq!(parsed.warnings.len(), 1, "{:#?}", parsed.warnings);
    assert_eq!(parsed.warnings[0].line, 4);
    assert_eq!(parsed.dbc.messages[0].signals.len(), 3);
    assert_eq!(parsed.dbc.messages[0].signal("S").unwrap().start_bit, 0);
}

#[test]
fn new_symbols_on_the_ns_line_itself() {
    let dbc = parse_clean("NS_ : CM_ BA_\n\tVAL_\nBS_:\nBU_: A\n");
    assert_eq!(dbc.new_symbols, ["CM_", "BA_", "VAL_"]);
    assert_eq!(dbc.nodes.len(), 1);
}

#[test]
fn unknown_comment_object_is_skipped_with_a_warning() {
    let parsed = parse_ok("CM_ XX_ 1 \"text; with semicolon\";\nBO_ 1 M: 8 A\n");
    assert!(has_warning(
        &parsed,
        "CM_ for XX_, which is not BU_, BO_, SG_, EV_"
    ));
    assert_eq!((parsed.warnings[0].line, parsed.warnings[0].column), (1, 5));
    assert_eq!(parsed.dbc.messages.len(), 1);
}

#[test]
fn unescaped_quotes_inside_a_comment_are_kept() {
    let parsed = parse_ok(&format!(
        "{MESSAGE}CM_ SG_ 100 Speed \"the \"real\" speed\";\nCM_ BO_ 100 \"plain\";\n"
    ));
    let m = &parsed.dbc.messages[0];
    assert_eq!(
        m.signal("Speed").unwrap().comment.as_deref(),
        Some("the \"real\" speed")
    );
    assert_eq!(m.comment.as_deref(), Some("plain"));
    assert!(has_warning(&parsed, "unescaped '\"' inside"));
    assert_eq!(parsed.warnings.len(), 1);
    // The writer escapes them, so the text reads back without a warning.
    let again = parse_clean(&write(&parsed.dbc));
    assert_eq!(again, parsed.dbc);
}

#[test]
fn unquoted_attribute_value_is_read_as_text() {
    let parsed = parse_ok(&format!(
        "{MESSAGE}BA_DEF_ BO_ \"GenMsgSendType\" ENUM \"Cyclic\",\"Event\";\nBA_ \"GenMsgSendType\" BO_ 100 Event;\n"
    ));
    assert!(has_warning(
        &parsed,
        "attribute value `Event` is not quoted"
    ));
    assert_eq!(
        parsed.dbc.message_send_type(MessageId(100)).as_deref(),
        Some("Event")
    );
}

#[test]
fn duplicate_message_ids_warn_and_references_go_to_the_first() {
    let parsed = parse_ok("BO_ 5 First: 8 A\nBO_ 5 Second: 8 A\nCM_ BO_ 5 \"hello\";\n");
    assert!(has_warning(
        &parsed,
        "message id 5 of Second is already used by First"
    ));
    assert_eq!((parsed.warnings[0].line, parsed.warnings[0].column), (2, 1));
    assert_eq!(parsed.dbc.messages[0].comment.as_deref(), Some("hello"));
    assert_eq!(parsed.dbc.messages[1].comment, None);
    assert_eq!(
        parsed.dbc.message_by_id(MessageId(5)).unwrap().name,
        "First"
    );
}

#[test]
fn keyword_like_names_on_the_same_line_are_names() {
    // Found by cargo-fuzz: a sender called CAT_ ended the BO_TX_BU_ list after the
    // writer had joined two lists onto one line.
    let text = "BU_: A CAT_ B\nBO_ 100 M: 8 A\nBO_TX_BU_ 100 : A,B;\nBO_TX_BU_ 100 : CAT_,Gate;\n";
    let parsed = parse_ok(text);
    let names: Vec<&str> = parsed.dbc.nodes.iter().map(|n| n.name.as_str()).collect();
    assert_eq!(names, ["A", "CAT_", "B"]);
    assert_eq!(
        parsed.dbc.messages[0].extra_transmitters,
        ["A", "B", "CAT_", "Gate"]
    );
    let again = parse_ok(&write(&parsed.dbc));
    assert_eq!(again.dbc, parsed.dbc);
    // A keyword on the next line still ends a list that lacks its ';'.
    let parsed = parse_ok("BO_ 1 M: 8 A\nBO_TX_BU_ 1 : A,B\nCM_ \"x\";\n");
    assert_eq!(parsed.dbc.messages[0].extra_transmitters, ["A", "B"]);
    assert_eq!(parsed.dbc.comment.as_deref(), Some("x"));
}

#[test]
fn numbers_beyond_f64_are_clamped_with_a_warning() {
    let parsed = parse_ok("BO_ 1 M: 8 A\n SG_ S : 0|8@1+ (1,0) [-1e400|1e999] \"\" X\n");
    let s = &parsed.dbc.messages[0].signals[0];
    assert_eq!((s.min, s.max), (f64::MIN, f64::MAX));
    assert!(has_warning(
        &parsed,
        "number `-1e400` is beyond the range of a 64-bit float"
    ));
    let again = parse_ok(&write(&parsed.dbc));
    assert_eq!(again.dbc, parsed.dbc);
    assert!(again.warnings.is_empty(), "{:#?}", again.warnings);
}

#!/usr/bin/env python3
"""Generates crates/anafi/src/generated.rs from Parrot's ARSDK message XML.

The XML and its parser (arsdkparser.py) ship inside the parrot-olympe wheel from PyPI, which
scripts/test installs into .venv. Run:

    .venv/bin/python crates/anafi/codegen.py > crates/anafi/src/generated.rs

(the test `the_generated_messages_are_this_generators_output` regenerates and compares).
Every message of every drone feature becomes a Rust struct with typed fields, its id, its
buffer (non-ack, ack, high priority) and its encode/decode; every enum a Rust enum that keeps
unknown values (`Other`), so a newer drone's value is read, not refused. The SkyController's
own features (skyctrl, skyctrl_debug) are left out: they are the remote's, not a drone's.
"""

import os
import re
import sys
import sysconfig


def site_packages():
    return sysconfig.get_paths()["purelib"]


sys.path.insert(0, site_packages())
import arsdkparser  # noqa: E402  (from the parrot-olympe wheel)
from arsdkparser import ArArgType, ArBitfield, ArEnum, ArCmdBufferType, ArCmdListType  # noqa: E402

SKIP = {"skyctrl", "skyctrl_debug"}
RUST_KEYWORDS = {
    "as", "break", "const", "continue", "crate", "else", "enum", "extern", "false", "fn", "for",
    "if", "impl", "in", "let", "loop", "match", "mod", "move", "mut", "pub", "ref", "return",
    "self", "Self", "static", "struct", "super", "trait", "true", "type", "unsafe", "use",
    "where", "while", "async", "await", "dyn", "abstract", "become", "box", "do", "final",
    "macro", "override", "priv", "typeof", "unsized", "virtual", "yield", "try", "gen",
}


def snake(name):
    s = re.sub(r"([a-z0-9])([A-Z])", r"\1_\2", name)
    s = re.sub(r"([A-Z]+)([A-Z][a-z])", r"\1_\2", s)
    s = s.replace("-", "_").lower()
    if s[0].isdigit():
        s = "n" + s
    return s


def field(name):
    s = snake(name)
    return "r#" + s if s in RUST_KEYWORDS and s not in ("self", "Self", "crate", "super") else (
        s + "_" if s in ("self", "crate", "super") else s)


def module(name):
    s = snake(name)
    return s + "_" if s in RUST_KEYWORDS else s


def camel(name):
    if name.isupper() and len(name) > 1:
        name = name.capitalize()  # PCMD -> Pcmd
    parts = re.split(r"[_\W]+", name)
    out = "".join(p[:1].upper() + p[1:] for p in parts if p)
    if out[0].isdigit():
        out = "N" + out
    return out


def variant(name):
    v = camel(name)
    return v if v not in ("Self", "Other") else v + "_"


SCALAR = {
    ArArgType.I8: ("i8", "i8"), ArArgType.U8: ("u8", "u8"), ArArgType.I16: ("i16", "i16"),
    ArArgType.U16: ("u16", "u16"), ArArgType.I32: ("i32", "i32"), ArArgType.U32: ("u32", "u32"),
    ArArgType.I64: ("i64", "i64"), ArArgType.U64: ("u64", "u64"), ArArgType.FLOAT: ("f32", "f32"),
    ArArgType.DOUBLE: ("f64", "f64"), ArArgType.STRING: ("::std::string::String", "string"),
    ArArgType.BINARY: ("::std::vec::Vec<u8>", "binary"),
}

BUFFER = {ArCmdBufferType.NON_ACK: "NonAck", ArCmdBufferType.ACK: "Ack",
          ArCmdBufferType.HIGH_PRIO: "HighPrio"}
LIST = {ArCmdListType.NONE: "None", ArCmdListType.LIST: "List", ArCmdListType.MAP: "Map"}


def one_line(text):
    text = re.sub(r"\s+", " ", (text or "")).strip()
    text = text.replace("*/", "* /")
    return text[:200]


def title(doc):
    if doc is None:
        return ""
    if isinstance(doc, str):
        return one_line(doc)
    return one_line(getattr(doc, "title", "") or getattr(doc, "desc", ""))


def load():
    xml = os.path.join(site_packages(), "arsdk", "xml")
    ctx = arsdkparser.ArParserCtx()
    arsdkparser.parse_xml(ctx, os.path.join(xml, "generic.xml"))
    for f in sorted(os.listdir(xml)):
        if f.endswith(".xml") and f != "generic.xml":
            arsdkparser.parse_xml(ctx, os.path.join(xml, f))
    return ctx


class Out:
    def __init__(self):
        self.lines = []

    def __call__(self, text=""):
        self.lines.append(text)


def enum_name(e, msg=None):
    # Project enums are named Class_Msg_Arg by the parser; feature enums by their own name.
    if msg is not None and msg.cls is not None:
        return camel(msg.name) + camel(e.name.split("_")[-1])
    return camel(e.name)


def variants(e):
    """Each value with its Rust variant name, made unique by trailing underscores."""
    seen, out = set(), []
    for v in e.values:
        vn = variant(v.name)
        while vn in seen:
            vn += "_"
        seen.add(vn)
        out.append((v, vn))
    return out


def emit_enum(o, name, e):
    o(f"/// {title(e.doc)}")
    o("#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]")
    o(f"pub enum {name} {{")
    for v, vn in variants(e):
        doc = title(v.doc)
        if doc:
            o(f"    /// {doc}")
        o(f"    {vn},")
    o("    /// A value this build's XML does not name (a newer drone's).")
    o("    Other(i32),")
    o("}")
    o(f"impl {name} {{")
    o("    pub fn from_i32(v: i32) -> Self {")
    o("        match v {")
    for v, vn in variants(e):
        o(f"            {int(v.value)} => {name}::{vn},")
    o(f"            v => {name}::Other(v),")
    o("        }")
    o("    }")
    o("    pub fn to_i32(self) -> i32 {")
    o("        match self {")
    for v, vn in variants(e):
        o(f"            {name}::{vn} => {int(v.value)},")
    o(f"            {name}::Other(v) => v,")
    o("        }")
    o("    }")
    o("}")
    o(f"impl ::core::default::Default for {name} {{")
    o("    fn default() -> Self {")
    first = e.values[0] if e.values else None
    o(f"        {name}::from_i32({int(first.value) if first else 0})")
    o("    }")
    o("}")


def arg_type(arg, msg, local_enums):
    t = arg.argType
    if isinstance(t, ArEnum):
        return (local_enums[id(t)], "enum")
    if isinstance(t, ArBitfield):
        return SCALAR[t.btfType]
    return SCALAR[t]


def emit_message(o, ftr, msg, struct, local_enums, class_id, table):
    kind = "Command" if isinstance(msg, arsdkparser.ArCmd) else "Event"
    full = ".".join(x for x in (ftr.name, msg.cls.name if msg.cls else None, msg.name) if x)
    doc = title(msg.doc)
    o(f"/// `{full}` ({kind.lower()}){': ' + doc if doc else ''}")
    o("#[derive(Debug, Clone, PartialEq, Default)]")
    fields = []
    for a in msg.args:
        rust, wire = arg_type(a, msg, local_enums)
        fields.append((field(a.name), rust, wire, a))
    if fields:
        o(f"pub struct {struct} {{")
        for f, rust, _, a in fields:
            d = title(a.doc)
            if d:
                o(f"    /// {d}")
            o(f"    pub {f}: {rust},")
        o("}")
    else:
        o(f"pub struct {struct};")
    o(f"impl crate::message::Message for {struct} {{")
    o(f"    const ID: crate::message::MessageId = crate::message::MessageId::new({ftr.featureId}, {class_id}, {msg.cmdId});")
    o(f"    const NAME: &'static str = \"{full}\";")
    o(f"    const KIND: crate::message::Kind = crate::message::Kind::{kind};")
    o(f"    const BUFFER: crate::message::Buffer = crate::message::Buffer::{BUFFER[msg.bufferType]};")
    if fields:
        o("    fn encode_args(&self, w: &mut crate::message::Writer) {")
        for f, rust, wire, _ in fields:
            if wire == "enum":
                o(f"        w.i32(self.{f}.to_i32());")
            elif wire in ("string", "binary"):
                o(f"        w.{wire}(&self.{f});")
            else:
                o(f"        w.{wire}(self.{f});")
        o("    }")
        o("    fn decode_args(r: &mut crate::message::Reader<'_>) -> ::core::result::Result<Self, crate::message::DecodeError> {")
        o(f"        ::core::result::Result::Ok({struct} {{")
        for f, rust, wire, _ in fields:
            if wire == "enum":
                o(f"            {f}: {rust}::from_i32(r.i32()?),")
            else:
                o(f"            {f}: r.{wire}()?,")
        o("        })")
        o("    }")
    else:
        o("    fn encode_args(&self, _: &mut crate::message::Writer) {}")
        o("    fn decode_args(_: &mut crate::message::Reader<'_>) -> ::core::result::Result<Self, crate::message::DecodeError> {")
        o(f"        ::core::result::Result::Ok({struct})")
        o("    }")
    o("}")
    wires = ", ".join(f"crate::message::Wire::{camel(w)}" for _, _, w, _ in fields)
    names = ", ".join(f'"{a.name}"' for _, _, _, a in fields)
    table.append(f"    crate::message::MessageDesc {{ id: crate::message::MessageId::new({ftr.featureId}, {class_id}, {msg.cmdId}), "
                 f"name: \"{full}\", kind: crate::message::Kind::{kind}, buffer: crate::message::Buffer::{BUFFER[msg.bufferType]}, "
                 f"list: crate::message::ListKind::{LIST[msg.listType]}, args: &[{names}], wire: &[{wires}] }},")


def main():
    ctx = load()
    o = Out()
    o("// Generated by crates/anafi/codegen.py from Parrot's ARSDK XML (parrot-olympe 8.5.0 wheel).")
    o("// Do not edit: run `.venv/bin/python crates/anafi/codegen.py > crates/anafi/src/generated.rs`.")
    o("#![allow(clippy::all, non_camel_case_types, dead_code)]")
    o("")
    table = []
    for ftr in sorted(ctx.features, key=lambda f: f.featureId):
        if ftr.name in SKIP or not ftr.getMsgs():
            continue
        o(f"/// Feature `{ftr.name}` (id {ftr.featureId}): {title(ftr.doc)}")
        o(f"pub mod {module(ftr.name)} {{")
        local = {}
        # Feature-level enums (features) or per-message enums (projects, converted by the parser).
        # An enum may share its name with a message of the feature: the enum takes "Value".
        names = {camel(m.name) for m in ftr.getMsgs()}
        enum_out = Out()
        for e in ftr.enums:
            name = enum_name(e, e.msg) if e.msg is not None else camel(e.name)
            while name in names:
                name += "Value"
            names.add(name)
            local[id(e)] = (name if e.msg is None or e.msg.cls is None else
                            f"super::{module(e.msg.cls.name)}::{name}")
            enum_out.lines.append((e, name))
        if ftr.classes:
            by_class = {}
            for e, name in enum_out.lines:
                by_class.setdefault(id(e.msg.cls) if e.msg is not None else None, []).append((e, name))
            for cls in sorted(ftr.classes, key=lambda c: c.classId):
                o(f"    /// Class `{cls.name}` (id {cls.classId}): {title(cls.doc)}")
                o(f"    pub mod {module(cls.name)} {{")
                inner = Out()
                for e, name in by_class.get(id(cls), []):
                    emit_enum(inner, name, e)
                msgs = [m for m in ftr.getMsgs() if m.cls is cls]
                for m in sorted(msgs, key=lambda m: m.cmdId):
                    emit_message(inner, ftr, m, camel(m.name), local, cls.classId, table)
                for line in inner.lines:
                    o(("        " + line) if line else "")
                o("    }")
        else:
            inner = Out()
            for e, name in enum_out.lines:
                emit_enum(inner, name, e)
            local = {k: v.split("::")[-1] for k, v in local.items()}
            for m in sorted(ftr.getMsgs(), key=lambda m: m.cmdId):
                emit_message(inner, ftr, m, camel(m.name), local, 0, table)
            for line in inner.lines:
                o(("    " + line) if line else "")
        o("}")
        o("")
    o("/// Every message above, for naming and generic decoding of whatever arrives.")
    o("pub static MESSAGES: &[crate::message::MessageDesc] = &[")
    o.lines.extend(table)
    o("];")
    sys.stdout.write("\n".join(o.lines) + "\n")


if __name__ == "__main__":
    main()

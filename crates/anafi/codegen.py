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
Every public item gets a doc comment from the XML's own text (a message's title, description
and trigger or result; an argument's, enum's or value's text), or, where the XML has none, one
from its name, kind, buffer and type, so the crate builds under `#![warn(missing_docs)]`.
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
BUFFER_DOC = {ArCmdBufferType.NON_ACK: "non-acknowledged buffer",
              ArCmdBufferType.ACK: "acknowledged buffer",
              ArCmdBufferType.HIGH_PRIO: "high-priority buffer"}
# Each enum's Rust path below the generated module and the arguments that carry it (for docs).
ENUM_PATH = {}
ENUM_USES = {}
LIST = {ArCmdListType.NONE: "None", ArCmdListType.LIST: "List", ArCmdListType.MAP: "Map"}


# Rustdoc from the XML's text. The XML's comments are Markdown written for Parrot's own
# documentation: `[Name](#feature-class-msg)` links into it (kept as the name in backticks),
# `[m]`-style units and ranges (escaped, or rustdoc takes them for links), "- " lists and line
# breaks that end a sentence (joined with "; " or ". "). The text is one paragraph, clipped to a
# few lines, and no line of it may start something Markdown reads as a block (a list, heading,
# quote or code fence).
LINK = re.compile(r"\[([^\]]*)\]\(#[^)]*\)")
BLOCK_START = re.compile(r"^([-+*>#=|~]|\d+[.)](\s|$)|```)")
WIDTH = 96
CONTINUES = {"a", "an", "the", "of", "to", "in", "on", "at", "by", "for", "from", "with", "and", "or",
             "than", "since", "between", "is", "are", "be", "as", "if", "when", "which", "that"}


def xml_text(doc, part="desc"):
    """One part (title, desc, triggered, result) of an XML comment, or the plain text."""
    if doc is None:
        return ""
    if isinstance(doc, str):
        return doc if part in ("title", "desc") else ""
    return getattr(doc, part, None) or ""


def escape(text):
    """`text` with `[`, `]` and `<` escaped outside code spans, code spans balanced."""
    parts = text.split("`")
    if len(parts) % 2 == 0:  # an unclosed code span: its backtick goes
        parts[-2:] = [parts[-2] + parts[-1]]
    for i in range(0, len(parts), 2):
        parts[i] = re.sub(r"([\[\]<])", r"\\\1", parts[i])
    return "`".join(parts)


def prose(text, limit=300):
    """XML comment text as one rustdoc-safe Markdown paragraph of at most about `limit` chars."""
    out = ""
    for line in (text or "").replace("\\_", "_").splitlines():
        line = line.strip()
        if not line:
            continue
        item = re.match(r"^[-*]\s+(.*)$", line)
        if item:
            line = item.group(1)
        if out:
            # The XML's line breaks often end a sentence it did not punctuate; not after a word
            # that needs more.
            ended = out.endswith((":", ";", ".", ",", "!", "?", "(", "/")) or (
                out.rsplit(" ", 1)[-1].lower() in CONTINUES)
            if not ended and (item or re.match(r"^[-+]?\d", line)):
                out += "; "
            elif not ended and line[:1].isupper():
                out += ". "
            else:
                out += " "
        out += line
    out = re.sub(r"\s+", " ", LINK.sub(lambda m: "`" + m.group(1).replace("`", "") + "`", out))
    out = out.strip()
    if len(out) > limit:
        cut = out.rfind(". ", 0, limit)
        if cut > limit // 2:
            out = out[:cut + 1]
        else:
            cut = out.rfind(" ", 0, limit - 3)
            out = out[:cut if cut > 0 else limit - 3].rstrip(" ,;:(") + "..."
    out = escape(out)
    if BLOCK_START.match(out):
        out = "\\" + out
    return out


def sentence(text):
    """`text` with a capital first letter and a full stop."""
    if not text:
        return text
    if text[0].islower():
        text = text[0].upper() + text[1:]
    return text if text.rstrip("*`)'\"").endswith((".", "!", "?", ":")) else text + "."


def with_value(text, value):
    """A value's doc `text` (a sentence) with its wire value before the full stop."""
    if text.endswith(".") and not text.endswith("..."):
        text = text[:-1]
    return f"{text} (wire value {value})."


def wrap(text, indent=""):
    """`text` as `///` lines of about WIDTH chars; a line never starts a Markdown block."""
    lines, cur = [], ""
    for word in text.split(" "):
        if cur and len(cur) + 1 + len(word) > WIDTH and not BLOCK_START.match(word):
            lines.append(cur)
            cur = word
        else:
            cur = f"{cur} {word}" if cur else word
    if cur:
        lines.append(cur)
    return [f"{indent}/// {line}" for line in lines]


def docs(o, paragraphs, indent=""):
    """Writes the non-empty `paragraphs` as one doc comment, a blank `///` between them."""
    first = True
    for para in paragraphs:
        if not para:
            continue
        if not first:
            o(f"{indent}///")
        for line in wrap(para, indent):
            o(line)
        first = False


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


def emit_enum(o, name, e, uses):
    doc = prose(xml_text(e.doc))
    if not doc:
        used = ", ".join(f"`{u}`" for u in uses[:3]) + (" and others" if len(uses) > 3 else "")
        doc = f"The values of the ARSDK enum `{e.name}`" + (f", carried by {used}" if used else "")
    docs(o, [sentence(doc)])
    o("#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]")
    o(f"pub enum {name} {{")
    for v, vn in variants(e):
        docs(o, [with_value(sentence(prose(xml_text(v.doc)) or f"`{v.name}`"), int(v.value))], "    ")
        o(f"    {vn},")
    o("    /// A value this build's XML does not name (a newer drone's).")
    o("    Other(i32),")
    o("}")
    o(f"impl {name} {{")
    o("    /// The variant for wire value `v`; a value the XML does not name is kept as `Other(v)`.")
    o("    pub fn from_i32(v: i32) -> Self {")
    o("        match v {")
    for v, vn in variants(e):
        o(f"            {int(v.value)} => {name}::{vn},")
    o(f"            v => {name}::Other(v),")
    o("        }")
    o("    }")
    o("    /// The `i32` the ARSDK puts on the wire for this value (`Other(v)` gives back `v`).")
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


def arg_doc(a, full, rust):
    """An argument's doc: the XML's (its enum's, for an enum the parser moved it to), or one
    from its name and type."""
    t = a.argType
    doc = prose(xml_text(a.doc)) or (prose(xml_text(t.doc)) if isinstance(t, ArEnum) else "")
    if not doc and a.name == "list_flags":
        doc = "Where this item stands in its list or map (first, last, empty, remove)"
    if not doc and a.name == "use_default":
        doc = "The parameters that take their default value rather than the one in this message"
    if not doc:
        doc = f"The `{a.name}` argument of `{full}` (`{rust.split('::')[-1]}`)"
    doc = sentence(doc)
    if isinstance(t, ArBitfield):
        doc += (f" A bitfield of `{ENUM_PATH.get(id(t.enum), camel(t.enum.name))}` values: bit `1 << v`"
                " stands for value `v`.")
    return doc


def emit_message(o, ftr, msg, struct, local_enums, class_id, table):
    kind = "Command" if isinstance(msg, arsdkparser.ArCmd) else "Event"
    full = full_name(ftr, msg)
    how = [kind.lower(), BUFFER_DOC[msg.bufferType]]
    if msg.listType == ArCmdListType.LIST:
        how.append("an item of a list")
    elif msg.listType == ArCmdListType.MAP:
        how.append(f"an item of a map keyed by `{msg.mapKey.name}`" if msg.mapKey
                   else "an item of a map")
    head = f"`{full}` ({', '.join(how)})"
    summary = prose(xml_text(msg.doc, "title"), 200)
    desc = prose(xml_text(msg.doc, "desc"))
    title = summary.rstrip(".")
    if title and desc.lower() in (title.lower(), title.lower() + "."):
        desc = ""  # the title again
    elif title and desc.lower().startswith(title.lower() + ". "):
        desc = desc[len(title) + 2:]  # the title again, then more
    when = prose(xml_text(msg.doc, "triggered" if kind == "Event" else "result"), 200)
    if when == "None":  # a few of the XML's comments say so instead of leaving it out
        when = ""
    deprecated = ""
    if msg.isDeprecated:
        by = prose(xml_text(msg.doc, "replacedBy"), 100)
        deprecated = "Deprecated by Parrot" + (f"; replaced by {by}" if by else "") + "."
    docs(o, [head + (": " + sentence(summary) if summary else "."), sentence(desc),
             ("Triggered: " if kind == "Event" else "Result: ") + sentence(when) if when else "",
             deprecated])
    o("#[derive(Debug, Clone, PartialEq, Default)]")
    fields = []
    for a in msg.args:
        rust, wire = arg_type(a, msg, local_enums)
        fields.append((field(a.name), rust, wire, a))
    if fields:
        o(f"pub struct {struct} {{")
        for f, rust, _, a in fields:
            docs(o, [arg_doc(a, full, rust)], "    ")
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


def full_name(ftr, msg):
    return ".".join(x for x in (ftr.name, msg.cls.name if msg.cls else None, msg.name) if x)


def feature_enums(ftr):
    """The feature's enums with their Rust names, and each enum's path from the feature's module.

    Feature-level enums (features) or per-message enums (projects, converted by the parser).
    An enum may share its name with a message of the feature: the enum takes "Value"."""
    local, named = {}, []
    names = {camel(m.name) for m in ftr.getMsgs()}
    for e in ftr.enums:
        name = enum_name(e, e.msg) if e.msg is not None else camel(e.name)
        while name in names:
            name += "Value"
        names.add(name)
        local[id(e)] = (name if e.msg is None or e.msg.cls is None else
                        f"super::{module(e.msg.cls.name)}::{name}")
        named.append((e, name))
    return local, named


def features(ctx):
    return [f for f in sorted(ctx.features, key=lambda f: f.featureId)
            if f.name not in SKIP and f.getMsgs()]


def main():
    ctx = load()
    for ftr in features(ctx):
        local, _ = feature_enums(ftr)
        for key, path in local.items():
            ENUM_PATH[key] = module(ftr.name) + "::" + path.replace("super::", "")
        for m in ftr.getMsgs():
            for a in m.args:
                t = a.argType.enum if isinstance(a.argType, ArBitfield) else a.argType
                if isinstance(t, ArEnum):
                    ENUM_USES.setdefault(id(t), []).append(f"{full_name(ftr, m)}.{a.name}")
    o = Out()
    o("// Generated by crates/anafi/codegen.py from Parrot's ARSDK XML (parrot-olympe 8.5.0 wheel).")
    o("// Do not edit: run `.venv/bin/python crates/anafi/codegen.py > crates/anafi/src/generated.rs`.")
    o("#![allow(clippy::all, non_camel_case_types, dead_code)]")
    o("")
    table = []
    for ftr in features(ctx):
        about = sentence(prose(xml_text(ftr.doc), 200)) or f"the messages of `{ftr.name}.xml`."
        docs(o, [f"Feature `{ftr.name}` (id {ftr.featureId}): {about}"])
        o(f"pub mod {module(ftr.name)} {{")
        local, named = feature_enums(ftr)
        if ftr.classes:
            by_class = {}
            for e, name in named:
                by_class.setdefault(id(e.msg.cls) if e.msg is not None else None, []).append((e, name))
            for cls in sorted(ftr.classes, key=lambda c: c.classId):
                about = (sentence(prose(xml_text(cls.doc), 200))
                         or f"the `{cls.name}` messages of feature `{ftr.name}`.")
                docs(o, [f"Class `{cls.name}` (id {cls.classId}): {about}"], "    ")
                o(f"    pub mod {module(cls.name)} {{")
                inner = Out()
                for e, name in by_class.get(id(cls), []):
                    emit_enum(inner, name, e, ENUM_USES.get(id(e), []))
                msgs = [m for m in ftr.getMsgs() if m.cls is cls]
                for m in sorted(msgs, key=lambda m: m.cmdId):
                    emit_message(inner, ftr, m, camel(m.name), local, cls.classId, table)
                for line in inner.lines:
                    o(("        " + line) if line else "")
                o("    }")
        else:
            inner = Out()
            for e, name in named:
                emit_enum(inner, name, e, ENUM_USES.get(id(e), []))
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

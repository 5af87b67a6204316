//! Host-side measurement tool for the firmware example (plain std, no dependencies; `run.sh` builds it
//! with `rustc -O`).
//!
//! ```text
//! measure sizes ELF
//!     Section sizes of a Cortex-M ELF: flash (everything loaded into flash: vector table, code, read-only
//!     data, the load image of .data) and static RAM (.data + .bss + .uninit).
//! measure calls ELF TRACE SYMBOL[=OUTFILE]...
//!     Exact instruction counts of every call of each function SYMBOL (one pass; TRACE may be a FIFO) in a QEMU `-singlestep -d exec,nochain`
//!     trace (one line per executed instruction, with its PC): a call runs from the first instruction at
//!     SYMBOL's address to the first instruction executed back in the calling function, callees included.
//!     Also lists every function executed during the calls and the sum of their sizes (the flash bytes of
//!     the code a call needs).
//! measure symbol ELF SYMBOL
//!     Address and size of one symbol.
//! ```
//! Output is `key=value` lines.

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader};
use std::process::ExitCode;

/// One entry of the ELF symbol table.
#[derive(Clone, Debug)]
struct Symbol {
    name: String,
    addr: u32,
    size: u32,
    is_func: bool,
}

/// One section header.
#[derive(Clone, Debug)]
struct Section {
    name: String,
    kind: u32,
    flags: u32,
    size: u32,
}

const SHT_NOBITS: u32 = 8;
const SHT_SYMTAB: u32 = 2;
const SHF_WRITE: u32 = 1;
const SHF_ALLOC: u32 = 2;
const STT_FUNC: u8 = 2;

struct Elf {
    sections: Vec<Section>,
    symbols: Vec<Symbol>,
}

fn u16_at(b: &[u8], o: usize) -> Result<u16, String> {
    b.get(o..o + 2).map(|s| u16::from_le_bytes([s[0], s[1]])).ok_or_else(|| format!("ELF truncated at {o}"))
}

fn u32_at(b: &[u8], o: usize) -> Result<u32, String> {
    b.get(o..o + 4).map(|s| u32::from_le_bytes([s[0], s[1], s[2], s[3]])).ok_or_else(|| format!("ELF truncated at {o}"))
}

fn c_str(b: &[u8], o: usize) -> Result<String, String> {
    let tail = b.get(o..).ok_or_else(|| format!("string offset {o} out of range"))?;
    let end = tail.iter().position(|&c| c == 0).ok_or("unterminated string")?;
    Ok(String::from_utf8_lossy(&tail[..end]).into_owned())
}

impl Elf {
    /// Parses a little-endian ELF32 file (what rustc emits for thumbv6m/thumbv7em).
    fn parse(b: &[u8]) -> Result<Elf, String> {
        if b.len() < 52 || &b[..4] != b"\x7fELF" {
            return Err("not an ELF file".into());
        }
        if b[4] != 1 || b[5] != 1 {
            return Err("not a little-endian ELF32 file".into());
        }
        let shoff = u32_at(b, 0x20)? as usize;
        let shentsize = u16_at(b, 0x2E)? as usize;
        let shnum = u16_at(b, 0x30)? as usize;
        let shstrndx = u16_at(b, 0x32)? as usize;
        struct Raw {
            name: u32,
            kind: u32,
            flags: u32,
            offset: u32,
            size: u32,
            link: u32,
            entsize: u32,
        }
        let mut raw = Vec::with_capacity(shnum);
        for i in 0..shnum {
            let h = shoff + i * shentsize;
            raw.push(Raw {
                name: u32_at(b, h)?,
                kind: u32_at(b, h + 4)?,
                flags: u32_at(b, h + 8)?,
                offset: u32_at(b, h + 16)?,
                size: u32_at(b, h + 20)?,
                link: u32_at(b, h + 24)?,
                entsize: u32_at(b, h + 36)?,
            });
        }
        let shstr = raw.get(shstrndx).ok_or("bad section name table index")?.offset as usize;
        let mut sections = Vec::new();
        for r in &raw {
            sections.push(Section {
                name: c_str(b, shstr + r.name as usize)?,
                kind: r.kind,
                flags: r.flags,
                size: r.size,
            });
        }
        let mut symbols = Vec::new();
        for r in raw.iter().filter(|r| r.kind == SHT_SYMTAB) {
            let strtab = raw.get(r.link as usize).ok_or("bad string table link")?.offset as usize;
            let entsize = if r.entsize == 0 { 16 } else { r.entsize as usize };
            for k in 0..(r.size as usize / entsize) {
                let e = r.offset as usize + k * entsize;
                let name = c_str(b, strtab + u32_at(b, e)? as usize)?;
                let value = u32_at(b, e + 4)?;
                let size = u32_at(b, e + 8)?;
                let info = *b.get(e + 12).ok_or("symbol table truncated")?;
                let shndx = u16_at(b, e + 14)?;
                if name.is_empty() || shndx == 0 {
                    continue;
                }
                let is_func = info & 0xF == STT_FUNC;
                // Thumb function symbols carry the Thumb bit in their value.
                let addr = if is_func { value & !1 } else { value };
                symbols.push(Symbol { name, addr, size, is_func });
            }
        }
        Ok(Elf { sections, symbols })
    }

    fn symbol(&self, name: &str) -> Option<&Symbol> {
        self.symbols.iter().find(|s| s.name == name)
    }
}

/// Maps addresses to the function containing them.
struct FunctionMap {
    /// (start, end, name, size), sorted by start, non-empty functions only.
    ranges: Vec<(u32, u32, String, u32)>,
}

impl FunctionMap {
    fn new(elf: &Elf) -> FunctionMap {
        let mut ranges: Vec<_> = elf
            .symbols
            .iter()
            .filter(|s| s.is_func && s.size > 0)
            .map(|s| (s.addr, s.addr + s.size, s.name.clone(), s.size))
            .collect();
        ranges.sort_by(|a, b| a.0.cmp(&b.0).then(b.1.cmp(&a.1)));
        ranges.dedup_by(|later, first| later.0 == first.0);
        FunctionMap { ranges }
    }

    /// Index of the function containing `pc`.
    fn find(&self, pc: u32) -> Option<usize> {
        let i = self.ranges.partition_point(|r| r.0 <= pc);
        if i == 0 {
            return None;
        }
        let r = &self.ranges[i - 1];
        (pc < r.1).then_some(i - 1)
    }
}

/// The PC of one QEMU exec-trace line: `Trace 0: 0x7f.. [00800408/00000910/00000010/ff000201] symbol`.
fn trace_pc(line: &str) -> Option<u32> {
    let open = line.find('[')?;
    let inner = &line[open + 1..];
    let pc = inner.split('/').nth(1)?;
    u32::from_str_radix(pc.trim(), 16).ok()
}

fn sizes(elf: &Elf) {
    let mut flash = 0u64;
    let mut ram = 0u64;
    for s in &elf.sections {
        if s.flags & SHF_ALLOC == 0 || s.size == 0 {
            continue;
        }
        let writable = s.flags & SHF_WRITE != 0;
        let loaded = s.kind != SHT_NOBITS;
        if !writable && loaded {
            flash += s.size as u64;
        }
        if writable {
            ram += s.size as u64;
            if loaded {
                // The initial values of .data are copied from flash at boot.
                flash += s.size as u64;
            }
        }
        let key: String =
            s.name.trim_start_matches('.').chars().map(|c| if c.is_alphanumeric() { c } else { '_' }).collect();
        println!("section_{key}_bytes={}", s.size);
    }
    println!("flash_bytes={flash}");
    // A heap would show up as the global allocator's entry points.
    let allocator =
        elf.symbols.iter().filter(|s| s.name.contains("__rust_alloc") || s.name.contains("__rg_alloc")).count();
    println!("allocator_symbols={allocator}");
    println!("static_ram_bytes={ram}");
}

/// Per-symbol state of [`calls`] while it reads the trace.
struct Counter {
    symbol: String,
    entry: u32,
    counts: Vec<u64>,
    executed: BTreeMap<usize, u64>,
    /// Some((caller function index, instructions so far)) while inside a call.
    inside: Option<(usize, u64)>,
}

impl Counter {
    fn step(&mut self, map: &FunctionMap, pc: u32, previous: Option<u32>) -> Result<(), String> {
        match self.inside.as_mut() {
            Some((caller, n)) => {
                let here = map.find(pc);
                if here == Some(*caller) {
                    self.counts.push(*n);
                    self.inside = None;
                } else {
                    *n += 1;
                    if let Some(f) = here {
                        *self.executed.entry(f).or_default() += 1;
                    }
                }
            }
            None if pc == self.entry => {
                let prev = previous.ok_or("trace starts inside the measured function")?;
                let caller = map.find(prev).ok_or_else(|| format!("no function contains the call site {prev:#x}"))?;
                if let Some(f) = map.find(pc) {
                    *self.executed.entry(f).or_default() += 1;
                }
                self.inside = Some((caller, 1));
            }
            None => {}
        }
        Ok(())
    }

    fn report(&self, map: &FunctionMap) -> Result<String, String> {
        if self.inside.is_some() {
            return Err(format!("trace ends inside a measured call of {}", self.symbol));
        }
        if self.counts.is_empty() {
            return Err(format!("no call of {} in the trace", self.symbol));
        }
        let counts = &self.counts;
        let min = *counts.iter().min().unwrap_or(&0);
        let max = *counts.iter().max().unwrap_or(&0);
        let mean = counts.iter().sum::<u64>() as f64 / counts.len() as f64;
        let mut out = String::new();
        out += &format!("calls={}\n", counts.len());
        out += &format!("instructions_min={min}\n");
        out += &format!("instructions_max={max}\n");
        out += &format!("instructions_mean={mean:.1}\n");
        out += &format!("instructions_each={}\n", counts.iter().map(|c| c.to_string()).collect::<Vec<_>>().join(","));
        let mut code = 0u64;
        for (&f, &n) in &self.executed {
            let (start, _, name, size) = &map.ranges[f];
            out += &format!("function addr={start:#010x} size={size} executed={n} name={name}\n");
            code += *size as u64;
        }
        out += &format!("inference_flash_bytes={code}\n");
        Ok(out)
    }
}

/// Counts the calls of every `SYMBOL` (or `SYMBOL=OUTFILE`) in one pass over the trace, which may be a
/// FIFO (run.sh pipes QEMU's trace through one instead of writing it to disk). A bare `SYMBOL` reports
/// to stdout, `SYMBOL=OUTFILE` to that file.
fn calls(elf: &Elf, trace_path: &str, targets: &[String]) -> Result<(), String> {
    let map = FunctionMap::new(elf);
    let mut counters = Vec::new();
    let mut outputs = Vec::new();
    for t in targets {
        let (symbol, out) = match t.split_once('=') {
            Some((s, o)) => (s, Some(o.to_string())),
            None => (t.as_str(), None),
        };
        let sym = elf.symbol(symbol).ok_or_else(|| format!("symbol {symbol} not found in the ELF"))?;
        counters.push(Counter { symbol: symbol.into(), entry: sym.addr, counts: Vec::new(), executed: BTreeMap::new(), inside: None });
        outputs.push(out);
    }
    let file = std::fs::File::open(trace_path).map_err(|e| format!("{trace_path}: {e}"))?;
    let mut previous: Option<u32> = None;
    for line in BufReader::with_capacity(1 << 20, file).lines() {
        let line = line.map_err(|e| format!("{trace_path}: {e}"))?;
        let Some(pc) = trace_pc(&line) else { continue };
        for c in counters.iter_mut() {
            c.step(&map, pc, previous)?;
        }
        previous = Some(pc);
    }
    for (c, out) in counters.iter().zip(&outputs) {
        let text = c.report(&map)?;
        match out {
            Some(path) => std::fs::write(path, text).map_err(|e| format!("{path}: {e}"))?,
            None => print!("{text}"),
        }
    }
    Ok(())
}

fn run(args: &[String]) -> Result<(), String> {
    let usage = "usage: measure sizes ELF | measure calls ELF TRACE SYMBOL[=OUT]... | measure symbol ELF SYMBOL";
    let cmd = args.get(1).ok_or(usage)?;
    let elf_path = args.get(2).ok_or(usage)?;
    let bytes = std::fs::read(elf_path).map_err(|e| format!("{elf_path}: {e}"))?;
    let elf = Elf::parse(&bytes).map_err(|e| format!("{elf_path}: {e}"))?;
    match cmd.as_str() {
        "sizes" => {
            sizes(&elf);
            Ok(())
        }
        "calls" => {
            let targets = args.get(4..).filter(|t| !t.is_empty()).ok_or(usage)?;
            calls(&elf, args.get(3).ok_or(usage)?, targets)
        }
        "symbol" => {
            let name = args.get(3).ok_or(usage)?;
            let s = elf.symbol(name).ok_or_else(|| format!("symbol {name} not found"))?;
            println!("addr={:#010x}", s.addr);
            println!("size={}", s.size);
            Ok(())
        }
        _ => Err(usage.into()),
    }
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().collect();
    match run(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("measure: {e}");
            ExitCode::FAILURE
        }
    }
}

//! `adr-mvs`: the host simulator's command line.

use std::process::ExitCode;

const USAGE: &str = "usage: adr-mvs <command>\n\ncommands:\n  version   print versions\n  ops       list the kernel's operators\n";

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match args.first().map(String::as_str) {
        None | Some("version") | Some("--version") | Some("-V") => {
            println!(
                "adr-mvs {} (kernel {})",
                env!("CARGO_PKG_VERSION"),
                adr_mvs_kernel::VERSION
            );
            ExitCode::SUCCESS
        }
        Some("ops") => {
            for op in adr_mvs_kernel::OPERATORS {
                println!("{op}");
            }
            ExitCode::SUCCESS
        }
        Some("help") | Some("--help") | Some("-h") => {
            print!("{USAGE}");
            ExitCode::SUCCESS
        }
        Some(other) => {
            eprintln!("adr-mvs: unknown command `{other}`\n\n{USAGE}");
            ExitCode::from(2)
        }
    }
}

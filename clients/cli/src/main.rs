//! holoctl: the operator's command line for a holoplan server (being built: issue "Clients and
//! operations").

fn main() {
    eprintln!("holoctl: not available yet; use grpcurl (see README.md)");
    std::process::exit(2);
}

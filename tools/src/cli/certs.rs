//! `encircle certs [SCENARIO] --out DIR`: makes a run's certificate authority and one
//! certificate per host of the scenario's `[deploy]` (docs/ARCHITECTURE.md §8.5), for a link that
//! runs TLS with mutual authentication. Copy `ca.pem` and each host's `<name>.pem` and
//! `<name>.key` to that host, keep `ca.key` (which signs them) off the hosts, and set
//! `deploy.certs = DIR` (the directory each host finds them in). The plant's launcher does this
//! itself, in the run's private directory, when it starts every host on one machine.
//!
//! The files are the same as these OpenSSL commands make (ECDSA P-256, the CA's constraint
//! `pathlen:0`, each host's certificate for both server and client use):
//!
//! ```text
//! openssl req -x509 -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes -keyout ca.key \
//!     -out ca.pem -subj "/CN=encircle run CA" -days 3650 \
//!     -addext basicConstraints=critical,CA:TRUE,pathlen:0 -addext keyUsage=keyCertSign,cRLSign
//! openssl req -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes -keyout uav1.key \
//!     -out uav1.csr -subj "/CN=uav1"
//! openssl x509 -req -in uav1.csr -CA ca.pem -CAkey ca.key -CAcreateserial -out uav1.pem \
//!     -days 3650 -extfile <(printf 'subjectAltName=DNS:uav1\nextendedKeyUsage=serverAuth,clientAuth')
//! ```

use std::path::PathBuf;
use std::process::ExitCode;

use encircle_tools::join::bad_input;
use encircle_tools::load_scenario;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Scenario file (its `[deploy]` names the hosts).
    pub scenario: Option<PathBuf>,
    /// Override a scenario key (`section.key=value`); repeatable.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// The directory to write the CA and the certificates into (made if missing).
    #[arg(long)]
    pub out: PathBuf,
}

pub fn main(args: Args) -> ExitCode {
    let scenario = match load_scenario(args.scenario.as_ref(), &args.set) {
        Ok(s) => s,
        Err(e) => return bad_input(e),
    };
    let hosts: Vec<String> = scenario
        .deploy
        .host
        .iter()
        .map(|h| h.name.clone())
        .collect();
    if hosts.is_empty() {
        return bad_input(
            "the scenario runs on one host ([deploy] lists no hosts): no certificates to make",
        );
    }
    let tunnel = match std::env::current_exe() {
        Ok(e) => e.with_file_name("encircle-tunnel"),
        Err(e) => return bad_input(format!("cannot find the encircle binary: {e}")),
    };
    let out = &args.out;
    if let Err(e) = crate::launch::link::make_certs(&tunnel, out, &scenario.name, &hosts) {
        eprintln!("error: {e}");
        return ExitCode::FAILURE;
    }
    println!(
        "the CA of {} and certificates for {} in {}:",
        scenario.name,
        hosts.join(", "),
        out.display()
    );
    println!("  every host needs ca.pem and its own <host>.pem and <host>.key; ca.key stays here");
    println!(
        "  set deploy.certs = {:?} (where each host finds them)",
        out.display().to_string()
    );
    ExitCode::SUCCESS
}

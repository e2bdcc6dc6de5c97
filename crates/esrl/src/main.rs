//! The `esrl` command: see the library (`esrl::run`) for the command line itself.

fn main() {
    // A closed pipe (`esrl maps | head`) ends the program quietly instead of with a panic.
    let default_hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let msg = info.payload().downcast_ref::<String>().map(String::as_str).unwrap_or("");
        if msg.contains("Broken pipe") {
            std::process::exit(0);
        }
        default_hook(info);
    }));
    std::process::exit(esrl::run(std::env::args_os()));
}

fn main() {
    println!("tiltlens");
}

use instructnav_models::local::{gemma3, tokenizer::GgufTokenizer};
fn main() {
    let path = std::path::Path::new("models/weights/gemma3-270m/gemma-3-270m-q4_k_m.gguf");
    let req = std::env::args().nth(1).as_deref() != Some("noreq");
    let t0 = std::time::Instant::now();
    let (m, ct) = gemma3::Gemma3::load(path, 1024, req).unwrap();
    let tk = GgufTokenizer::from_gguf(&ct).unwrap();
    println!("load {:.2}s requantized {}", t0.elapsed().as_secs_f64(), m.requantized);
    for s in ["Hello world", "The capital of France is", "<start_of_turn>user\nhi<end_of_turn>", "émoji 🤖 test  two  spaces\n\nnew"] {
        let ids = tk.encode(s, true).unwrap();
        println!("{s:?} -> {ids:?} -> {:?}", tk.decode(&ids).unwrap());
    }
    let ids = tk.encode("The capital of France is", true).unwrap();
    let mut cache = m.new_cache();
    let t0 = std::time::Instant::now();
    let mut logits = m.forward(&ids, &mut cache).unwrap();
    let tp = t0.elapsed().as_secs_f64();
    let mut out = vec![];
    let t0 = std::time::Instant::now();
    for _ in 0..20 {
        let next = gemma3::argmax(&logits).unwrap();
        out.push(next);
        logits = m.forward(&[next], &mut cache).unwrap();
    }
    let tg = t0.elapsed().as_secs_f64();
    println!("prompt {} tok in {tp:.3}s; gen 20 in {tg:.3}s ({:.1} tok/s): {:?}", ids.len(), 20.0 / tg, tk.decode(&out).unwrap());
}

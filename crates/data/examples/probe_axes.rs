use unigesture_data::synth::*;
use unigesture_data::TakeId;
fn main() {
    let rules = SynthRules::default();
    let a = synth_take(&rules, &TakeId::new(2, "scott", 0, 9, 9), 20.0, 3);
    let s = &a.audio.samples;
    let mut v = (0.0f64, 0usize);
    let mut c = std::collections::BTreeMap::<String, (f64, usize)>::new();
    for syl in &a.plan.syllables {
        let i0 = (syl.onset * 16000.0) as usize;
        let i1 = (syl.vowel_start * 16000.0) as usize;
        let i2 = (syl.vowel_end * 16000.0) as usize;
        for x in &s[i0..i1] { let e = c.entry(format!("{:?}", syl.consonant)).or_default(); e.0 += (*x as f64).powi(2); e.1 += 1; }
        for x in &s[i1..i2] { v.0 += (*x as f64).powi(2); v.1 += 1; }
    }
    println!("vowel rms {:.4}", (v.0 / v.1 as f64).sqrt());
    for (k, (e, n)) in c { println!("{k} rms {:.4}", (e / n as f64).sqrt()); }
    let jaw = a.face.index_of("jawOpen").unwrap();
    for f in (0..120).step_by(3) { print!("{:.2} ", a.face.frame(f)[jaw]); }
    println!();
}

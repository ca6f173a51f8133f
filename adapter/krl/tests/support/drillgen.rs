//! A drilling program shaped like the ones `reentry krl` renders (templates/krl): a main
//! program (INI fold with the $STOPMESS interrupt, BAS, tool/base, PTP home, calls) and
//! modules of `per_module` holes, each hole LIN approach / LIN hole / drilling cycle
//! ($OUT start, WAIT FOR $IN done with a $TIMER timeout) / LIN back out, the points in
//! each module's .dat. Hole k lies on a grid in BASE_DATA[1]; the tool points into the
//! material (tool X along −Z of the base).

use krl::Source;

/// Drilling-cycle signals used by the generated program.
pub const DRILL_OUT: usize = 17;
/// The drill's done input.
pub const DRILL_DONE: usize = 18;

/// Position of hole `k` in the base (mm).
pub fn hole(k: usize) -> (f64, f64, f64) {
    let (i, j) = (k % 400, (k / 400) % 250);
    (200.0 + 2.0 * i as f64, -500.0 + 4.0 * j as f64, 0.0)
}

/// Approach distance, mm.
pub const APPROACH: f64 = 30.0;

fn frame(name: &str, x: f64, y: f64, z: f64) -> String {
    format!("DECL FRAME {name}={{X {x:.3},Y {y:.3},Z {z:.3},A 0.000,B 90.000,C 0.000}}\r\n")
}

/// The .src/.dat files of a program with `holes` holes.
pub fn program(holes: usize, per_module: usize) -> Vec<Source> {
    let modules = holes.div_ceil(per_module);
    let mut out = vec![];
    let head = "&ACCESS RVP\r\n&REL 1\r\n&PARAM TEMPLATE = C:\\KRC\\Roboter\\Template\\vorgabe\r\n&PARAM EDITMASK = *\r\n";
    let mut main = format!(
        "{head}DEF DRILL ( )\r\n;FOLD INI\r\n  ;FOLD BASISTECH INI\r\n    GLOBAL INTERRUPT DECL 3 WHEN $STOPMESS==TRUE DO IR_STOPM ( )\r\n    INTERRUPT ON 3\r\n    BAS (#INITMOV,0 )\r\n  ;ENDFOLD (BASISTECH INI)\r\n;ENDFOLD (INI)\r\n;FOLD TOOL, BASE, SPEEDS\r\nBAS (#TOOL,1)\r\n$BASE = BASE_DATA[1]\r\nBAS (#VEL_PTP,20.000)\r\n$VEL.CP = 0.100\r\n;ENDFOLD\r\nPTP XHOME\r\n"
    );
    for m in 0..modules {
        main.push_str(&format!("DRILL_{:03} ( )\r\n", m + 1));
    }
    main.push_str("PTP XHOME\r\nEND\r\n");
    out.push(Source::new("drill.src", main));
    out.push(Source::new(
        "drill.dat",
        format!("{head}DEFDAT DRILL\r\nDECL AXIS XHOME={{A1 0.000,A2 -90.000,A3 90.000,A4 0.000,A5 90.000,A6 0.000}}\r\nENDDAT\r\n"),
    ));
    for m in 0..modules {
        let name = format!("DRILL_{:03}", m + 1);
        let mut src = format!("{head}DEF {name} ( )\r\n");
        let mut dat = format!("{head}DEFDAT {name}\r\n");
        for k in m * per_module..((m + 1) * per_module).min(holes) {
            let (x, y, z) = hole(k);
            dat.push_str(&frame(&format!("XH{k}"), x, y, z));
            dat.push_str(&frame(&format!("XA{k}"), x, y, z + APPROACH));
            src.push_str(&format!(
                ";FOLD HOLE H{k} (line {})\r\nLIN XA{k}\r\nLIN XH{k}\r\nCYCLE ( )\r\nLIN XA{k}\r\n;ENDFOLD\r\n",
                k + 2
            ));
        }
        src.push_str("END\r\n\r\nDEF CYCLE ( )\r\n");
        src.push_str(&format!(
            "WAIT SEC 0\r\n$TIMER_STOP[4] = TRUE\r\n$TIMER[4] = -20000\r\n$TIMER_STOP[4] = FALSE\r\nWAIT FOR NOT $IN[{d}] OR $TIMER_FLAG[4]\r\nIF $IN[{d}] THEN\r\n  HALT\r\nENDIF\r\n$OUT[{o}] = TRUE\r\n$TIMER_STOP[4] = TRUE\r\n$TIMER[4] = -20000\r\n$TIMER_STOP[4] = FALSE\r\nWAIT FOR $IN[{d}] OR $TIMER_FLAG[4]\r\n$TIMER_STOP[4] = TRUE\r\n$OUT[{o}] = FALSE\r\nIF NOT $IN[{d}] THEN\r\n  HALT\r\nENDIF\r\nEND\r\n",
            d = DRILL_DONE,
            o = DRILL_OUT
        ));
        dat.push_str("ENDDAT\r\n");
        out.push(Source::new(format!("{}.src", name.to_lowercase()), src));
        out.push(Source::new(format!("{}.dat", name.to_lowercase()), dat));
    }
    out
}

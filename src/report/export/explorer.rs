//! Disney's BRDF Explorer analytic `.brdf` files: the parameters with their
//! bounds and fitted values, and a GLSL `BRDF(L, V, N, X, Y)` in the project's
//! convention (f_r, no cosine; X the warp), so the fit can be inspected there.

use std::fmt::Write as _;

use crate::brdf::models::Model;

/// Models with a shader here: all of them.
pub const MODELS: &[&str] = &[
    "lambert",
    "phong",
    "blinn-phong",
    "ward-iso",
    "ward-aniso",
    "ward-duer",
    "cook-torrance",
    "oren-nayar",
    "silk-ward",
    "ward-gmd",
];

const WARD_LOBE: &str =
    "float wardLobe(vec3 L, vec3 V, vec3 N, vec3 X, vec3 Y, float rs, float ax, float ay, float phi0)
{
    float c = cos(radians(phi0));
    float s = sin(radians(phi0));
    vec3 XY = c * X + s * Y;
    vec3 YY = -s * X + c * Y;
    vec3 H = normalize(L + V);
    float hn = dot(H, N);
    float e = (pow(dot(H, XY) / ax, 2.0) + pow(dot(H, YY) / ay, 2.0)) / (hn * hn);
    return rs * exp(-e) / (4.0 * PI * ax * ay * sqrt(dot(N, L) * dot(N, V)));
}
";

fn body(model: &str) -> Option<&'static str> {
    Some(match model {
        "lambert" => "    return vec3(rho_d / PI);\n",
        "phong" => {
            "    vec3 R = 2.0 * dot(N, L) * N - L;
    return vec3(rho_d / PI + ks * (n + 2.0) / (2.0 * PI) * pow(max(dot(R, V), 0.0), n));
"
        }
        "blinn-phong" => {
            "    vec3 H = normalize(L + V);
    return vec3(rho_d / PI + ks * (n + 8.0) / (8.0 * PI) * pow(max(dot(N, H), 0.0), n));
"
        }
        "ward-duer" => {
            "    // Ward's lobe with cos θi cos θo in place of its square root.
    float lobe = wardLobe(L, V, N, X, Y, rho_s, alpha_x, alpha_y, phi0_deg);
    return vec3(rho_d / PI + lobe / sqrt(dot(N, L) * dot(N, V)));
"
        }
        "ward-gmd" => {
            "    float c = cos(radians(phi0_deg));
    float s = sin(radians(phi0_deg));
    vec3 h = L + V;
    float hn = dot(h, N);
    float e = (pow(dot(h, c * X + s * Y) / alpha_x, 2.0) + pow(dot(h, -s * X + c * Y) / alpha_y, 2.0)) / (hn * hn);
    return vec3(rho_d / PI + rho_s / (PI * alpha_x * alpha_y) * dot(h, h) / pow(hn, 4.0) * exp(-e));
"
        }
        "cook-torrance" => {
            "    float ci = dot(N, L);
    float co = dot(N, V);
    vec3 H = normalize(L + V);
    float nh = dot(N, H);
    float vh = dot(V, H);
    float tan2 = max(1.0 - nh * nh, 0.0) / (nh * nh);
    float D = exp(-tan2 / (m * m)) / (m * m * pow(nh, 4.0));
    float G = min(1.0, min(2.0 * nh * co / vh, 2.0 * nh * ci / vh));
    float F = f0 + (1.0 - f0) * pow(1.0 - vh, 5.0);
    return vec3(rho_d / PI + ks * F * D * G / (PI * ci * co));
"
        }
        "oren-nayar" => {
            "    float ci = dot(N, L);
    float co = dot(N, V);
    float s2 = sigma * sigma;
    float A = 1.0 - 0.5 * s2 / (s2 + 0.33);
    float B = 0.45 * s2 / (s2 + 0.09);
    // max(0, cos Δφ) sin α tan β: the tangent-plane parts of L and V.
    float t = max(dot(L, V) - ci * co, 0.0) / max(ci, co);
    return vec3(rho / PI * (A + B * t));
"
        }
        "ward-iso" => "    return vec3(rho_d / PI + wardLobe(L, V, N, X, Y, rho_s, alpha, alpha, 0.0));\n",
        "ward-aniso" => "    return vec3(rho_d / PI + wardLobe(L, V, N, X, Y, rho_s, alpha_x, alpha_y, phi0_deg));\n",
        "silk-ward" => {
            "    float ci = dot(N, L);
    float co = dot(N, V);
    vec3 B = normalize(L + 2.0 * co * N - V);
    float bn = dot(B, N);
    float tan2b = max(1.0 - bn * bn, 0.0) / (bn * bn);
    float diffuse = rho_d / PI * (k + 1.0) * 0.5 * pow(ci * co, k - 1.0) * (1.0 + c_r * exp(-tan2b / (w_r * w_r)));
    return vec3(diffuse + wardLobe(L, V, N, X, Y, rho_s, alpha_x, alpha_y, phi0_deg));
"
        }
        _ => return None,
    })
}

/// The `.brdf` text of `model` with parameters `p`, or None if it has no shader here.
pub fn brdf_file(model: &dyn Model, p: &[f64]) -> Option<String> {
    let body = body(model.name())?;
    let mut s = String::from("analytic\n\n# gonio fit of ");
    let _ = writeln!(s, "{} (f_r in 1/sr, no cosine; X = warp)\n", model.name());
    s.push_str("::begin parameters\n");
    for (q, v) in model.params().iter().zip(p) {
        let _ = writeln!(s, "float {} {} {} {}", q.name, q.lo, q.hi, v);
    }
    s.push_str("::end parameters\n\n::begin shader\n\nconst float PI = 3.14159265358979323846;\n\n");
    s.push_str(WARD_LOBE);
    s.push_str(
        "\nvec3 BRDF(vec3 L, vec3 V, vec3 N, vec3 X, vec3 Y)\n{\n    if (dot(N, L) <= 0.0 || dot(N, V) <= 0.0) return vec3(0.0);\n",
    );
    s.push_str(body);
    s.push_str("}\n\n::end shader\n");
    Some(s)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::brdf::models;

    #[test]
    fn every_model_has_a_shader_that_uses_each_of_its_parameters() {
        for m in models::MODELS {
            let p: Vec<f64> = m.params().iter().map(|q| q.lo).collect();
            let text = brdf_file(m, &p).unwrap_or_else(|| panic!("{} has no shader", m.name()));
            let shader = &text[text.find("::begin shader").unwrap()..];
            let body = &shader[shader.find("vec3 BRDF(").unwrap()..];
            for q in m.params() {
                assert!(
                    body.contains(q.name),
                    "{}: the shader does not use {}",
                    m.name(),
                    q.name
                );
            }
        }
    }
}

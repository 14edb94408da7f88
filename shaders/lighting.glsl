// Shared lighting: one directional light with a PCF shadow map plus hemispheric ambient.
uniform sampler2DShadow u_shadow_map;
uniform float u_shadow_on;      // 0 = no shadows
uniform vec2 u_shadow_texel;    // 1 / shadow map size
uniform vec3 u_light_dir;       // unit vector towards the light
uniform vec3 u_light_color;
uniform vec3 u_ambient_sky;
uniform vec3 u_ambient_ground;

float shadow_factor(vec4 light_clip) {
    if (u_shadow_on < 0.5) return 1.0;
    vec3 p = light_clip.xyz / light_clip.w * 0.5 + 0.5;
    if (p.x <= 0.0 || p.y <= 0.0 || p.x >= 1.0 || p.y >= 1.0 || p.z >= 1.0) return 1.0;
#ifdef SHADOW_1TAP
    return texture(u_shadow_map, p);     // one hardware 2x2 PCF tap (distant views)
#else
    // four bilinear-compared taps (each a hardware 2x2 PCF) -> soft 3x3-texel edge
    vec2 o = 0.75 * u_shadow_texel;
    float s = texture(u_shadow_map, vec3(p.xy + vec2(-o.x, -o.y), p.z))
            + texture(u_shadow_map, vec3(p.xy + vec2( o.x, -o.y), p.z))
            + texture(u_shadow_map, vec3(p.xy + vec2(-o.x,  o.y), p.z))
            + texture(u_shadow_map, vec3(p.xy + vec2( o.x,  o.y), p.z));
    return 0.25 * s;
#endif
}

vec3 ambient(vec3 n) {
    return mix(u_ambient_ground, u_ambient_sky, 0.5 + 0.5 * n.y);
}

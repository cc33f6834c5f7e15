#version 450
// Visibility, the merge draw's vertex stage: one triangle over the whole map (its corner of the
// layer, by the viewport), for visibility_merge.frag.glsl.
void main() {
  const vec2 corner = vec2(float((gl_VertexIndex & 1) * 4 - 1), float((gl_VertexIndex & 2) * 2 - 1));
  gl_Position = vec4(corner, 0.0, 1.0);
}

#version 450
// Visibility, vertex stage: hands the scene's world-space vertices to the tessellation stages,
// which split each triangle by the angle it subtends at this batch's shooter and project the
// pieces (visibility.tesc.glsl, visibility.tese.glsl).
layout(location = 0) in vec3 position;
layout(location = 1) in uint triangle;

layout(location = 0) out vec3 out_position;
layout(location = 1) flat out uint out_triangle;

void main() {
  out_position = position;
  out_triangle = triangle;
}

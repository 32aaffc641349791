// One TSDF voxel as both volumes store it (two words; layout in interface.h) and the running
// average that fuses one measurement into it. Shared by the dense grid (volume.glsl) and the
// hashed volume (hash_volume.glsl), so both fuse bit for bit alike.
#ifndef FUSION_TSDF_VOXEL_GLSL
#define FUSION_TSDF_VOXEL_GLSL

float voxel_tsdf(uvec2 vox) { return float(int(vox.x << 16) >> 16) / 32767.0; }
uint voxel_weight(uvec2 vox) { return vox.x >> 16; }
vec3 voxel_rgb(uvec2 vox) {
  return vec3(float(vox.y & 0xFFu), float((vox.y >> 8) & 0xFFu), float((vox.y >> 16) & 0xFFu));
}
uint voxel_color_weight(uvec2 vox) { return vox.y >> 24; }

uvec2 pack_voxel(float tsdf, uint weight, vec3 rgb, uint color_weight) {
  int t = int(round(clamp(tsdf, -1.0, 1.0) * 32767.0));
  uvec3 c = uvec3(clamp(round(rgb), 0.0, 255.0));
  return uvec2((uint(t) & 0xFFFFu) | (weight << 16),
               c.r | (c.g << 8) | (c.b << 16) | (color_weight << 24));
}

// Fuses a signed distance sdf (metres, measured depth minus voxel depth; the caller has dropped
// sdf < -truncation) into `vox`. `colour` says whether `rgba` (RGBA8 of the pixel) is fused too.
// Returns false where nothing would change (free space already certain), so the caller may
// spare the write.
bool fuse_voxel(inout uvec2 vox, float sdf, float truncation, uint max_weight, bool colour,
                uint rgba) {
  float tsdf = min(1.0, sdf / truncation);
  uint weight = voxel_weight(vox);
  if (!colour && weight == max_weight && tsdf == 1.0 && voxel_tsdf(vox) == 1.0) return false;
  float fused = (voxel_tsdf(vox) * float(weight) + tsdf) / float(weight + 1u);
  uint new_weight = min(weight + 1u, max_weight);
  vec3 rgb = voxel_rgb(vox);
  uint cw = voxel_color_weight(vox);
  if (colour) {
    vec3 sample_rgb = vec3(float(rgba & 0xFFu), float((rgba >> 8) & 0xFFu),
                           float((rgba >> 16) & 0xFFu));
    rgb = (rgb * float(cw) + sample_rgb) / float(cw + 1u);
    cw = min(cw + 1u, 255u);
  }
  vox = pack_voxel(fused, new_weight, rgb, cw);
  return true;
}

#endif

// The webgl target's executor (docs/targets/webgl.md). Python decides everything — the
// programs' sources, the GL calls of each draw's state, the order of draws and re-encoding
// passes — and sends a job of operations; this page only carries them out on one WebGL 2
// context and reads the result back. Rows of readPixels are bottom-up (GL ES 3.0 §4.3.1);
// Python flips them.
"use strict";

const RC = (() => {
  const canvas = document.getElementById("canvas");
  const gl = canvas.getContext("webgl2", {antialias: false, depth: false, stencil: false,
                                          alpha: true, premultipliedAlpha: false,
                                          preserveDrawingBuffer: false});
  const programs = new Map();   // key -> {program, uniforms: Map(name -> info), attributes}
  const targets = new Map();    // "w,h,storage,depth" -> framebuffer set
  const extensions = {};
  let target = null;
  let current = 0;              // which colour texture holds the result

  const COLOR = {float: ["RGBA32F", "RGBA", "FLOAT"], unorm8: ["RGBA8", "RGBA", "UNSIGNED_BYTE"],
                 srgb8: ["SRGB8_ALPHA8", "RGBA", "UNSIGNED_BYTE"]};
  const DEPTH = {float32: ["DEPTH32F_STENCIL8", "FLOAT_32_UNSIGNED_INT_24_8_REV"],
                 unorm24: ["DEPTH24_STENCIL8", "UNSIGNED_INT_24_8"]};
  const DEPTH_READ_VS = "#version 300 es\nvoid main() {\n" +
    "  vec2 p = vec2(gl_VertexID == 1 ? 3.0 : -1.0, gl_VertexID == 2 ? 3.0 : -1.0);\n" +
    "  gl_Position = vec4(p, 0.0, 1.0);\n}\n";
  // window-space depth copied texel for texel into a float colour buffer (WebGL 2 cannot
  // readPixels a depth buffer: GL ES 3.0 §4.3.1 reads colour only)
  const DEPTH_READ_FS = "#version 300 es\nprecision highp float;\nprecision highp sampler2D;\n" +
    "uniform sampler2D u_depth;\nout vec4 frag_color;\nvoid main() {\n" +
    "  frag_color = vec4(texelFetch(u_depth, ivec2(gl_FragCoord.xy), 0).r, 0.0, 0.0, 1.0);\n}\n";

  function init(names) {
    if (!gl) return {ok: false, why: "the browser gives no WebGL 2 context"};
    for (const n of names) extensions[n] = gl.getExtension(n) !== null;
    const constants = {};
    for (const k in WebGL2RenderingContext) {
      if (/^[A-Z0-9_]+$/.test(k)) constants[k] = WebGL2RenderingContext[k];
    }
    const dbg = gl.getExtension("WEBGL_debug_renderer_info");
    const lw = gl.getParameter(gl.ALIASED_LINE_WIDTH_RANGE);
    const ps = gl.getParameter(gl.ALIASED_POINT_SIZE_RANGE);
    return {
      ok: true, constants, extensions,
      info: {
        VERSION: gl.getParameter(gl.VERSION),
        SHADING_LANGUAGE_VERSION: gl.getParameter(gl.SHADING_LANGUAGE_VERSION),
        UNMASKED_VENDOR: dbg ? gl.getParameter(dbg.UNMASKED_VENDOR_WEBGL) : "",
        UNMASKED_RENDERER: dbg ? gl.getParameter(dbg.UNMASKED_RENDERER_WEBGL) : "",
        SUBPIXEL_BITS: gl.getParameter(gl.SUBPIXEL_BITS),
        ALIASED_LINE_WIDTH_RANGE: [lw[0], lw[1]],
        ALIASED_POINT_SIZE_RANGE: [ps[0], ps[1]],
        userAgent: navigator.userAgent,
      },
    };
  }

  function shader(kind, source) {
    const s = gl.createShader(kind);
    gl.shaderSource(s, source);
    gl.compileShader(s);
    if (!gl.getShaderParameter(s, gl.COMPILE_STATUS)) {
      const log = gl.getShaderInfoLog(s);
      gl.deleteShader(s);
      throw new Error((kind === gl.VERTEX_SHADER ? "vertex" : "fragment") +
                      " shader:\n" + log);
    }
    return s;
  }

  function link(key, vertex, fragment) {
    const vs = shader(gl.VERTEX_SHADER, vertex);
    let fs;
    try { fs = shader(gl.FRAGMENT_SHADER, fragment); } catch (e) { gl.deleteShader(vs); throw e; }
    const p = gl.createProgram();
    gl.attachShader(p, vs);
    gl.attachShader(p, fs);
    gl.linkProgram(p);
    gl.deleteShader(vs);
    gl.deleteShader(fs);
    if (!gl.getProgramParameter(p, gl.LINK_STATUS)) {
      const log = gl.getProgramInfoLog(p);
      gl.deleteProgram(p);
      throw new Error("link:\n" + log);
    }
    const uniforms = new Map();
    const n = gl.getProgramParameter(p, gl.ACTIVE_UNIFORMS);
    for (let i = 0; i < n; i++) {
      const u = gl.getActiveUniform(p, i);
      const name = u.name.replace(/\[0\]$/, "");
      uniforms.set(name, {type: u.type, size: u.size, location: gl.getUniformLocation(p, u.name)});
    }
    const attributes = new Map();
    const na = gl.getProgramParameter(p, gl.ACTIVE_ATTRIBUTES);
    for (let i = 0; i < na; i++) {
      const a = gl.getActiveAttrib(p, i);
      attributes.set(a.name, gl.getAttribLocation(p, a.name));
    }
    const entry = {program: p, uniforms, attributes};
    programs.set(key, entry);
    return {uniforms: [...uniforms.keys()], attributes: [...attributes.keys()]};
  }

  function compile(op) {
    if (programs.has(op.key)) {
      const e = programs.get(op.key);
      return {uniforms: [...e.uniforms.keys()], attributes: [...e.attributes.keys()]};
    }
    return link(op.key, op.vertex, op.fragment);
  }

  const SETTERS = {
    [WebGL2RenderingContext.FLOAT]: (l, v) => gl.uniform1fv(l, v),
    [WebGL2RenderingContext.FLOAT_VEC2]: (l, v) => gl.uniform2fv(l, v),
    [WebGL2RenderingContext.FLOAT_VEC3]: (l, v) => gl.uniform3fv(l, v),
    [WebGL2RenderingContext.FLOAT_VEC4]: (l, v) => gl.uniform4fv(l, v),
    [WebGL2RenderingContext.INT]: (l, v) => gl.uniform1iv(l, v),
    [WebGL2RenderingContext.BOOL]: (l, v) => gl.uniform1iv(l, v),
    [WebGL2RenderingContext.SAMPLER_2D]: (l, v) => gl.uniform1iv(l, v),
    [WebGL2RenderingContext.FLOAT_MAT3]: (l, v) => gl.uniformMatrix3fv(l, false, v),
    [WebGL2RenderingContext.FLOAT_MAT4]: (l, v) => gl.uniformMatrix4fv(l, false, v),
  };
  const COMPONENTS = {
    [WebGL2RenderingContext.FLOAT_VEC2]: 2, [WebGL2RenderingContext.FLOAT_VEC3]: 3,
    [WebGL2RenderingContext.FLOAT_VEC4]: 4, [WebGL2RenderingContext.FLOAT_MAT3]: 9,
    [WebGL2RenderingContext.FLOAT_MAT4]: 16,
  };

  // values: name -> flat list (matrices column-major); an array the compiler shortened
  // takes its first entries
  function setUniforms(entry, values) {
    for (const [name, value] of Object.entries(values)) {
      const u = entry.uniforms.get(name);
      if (!u) continue;
      const setter = SETTERS[u.type];
      if (!setter) throw new Error("uniform " + name + ": type " + u.type + " is not set here");
      const count = (COMPONENTS[u.type] || 1) * u.size;
      setter(u.location, value.slice(0, count));
    }
  }

  function texture(internal, format, type, w, h) {
    const t = gl.createTexture();
    gl.bindTexture(gl.TEXTURE_2D, t);
    gl.texStorage2D(gl.TEXTURE_2D, 1, gl[internal], w, h);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MIN_FILTER, gl.NEAREST);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MAG_FILTER, gl.NEAREST);
    gl.bindTexture(gl.TEXTURE_2D, null);
    return t;
  }

  function framebuffer(color, depth) {
    const f = gl.createFramebuffer();
    gl.bindFramebuffer(gl.FRAMEBUFFER, f);
    gl.framebufferTexture2D(gl.FRAMEBUFFER, gl.COLOR_ATTACHMENT0, gl.TEXTURE_2D, color, 0);
    if (depth) gl.framebufferTexture2D(gl.FRAMEBUFFER, gl.DEPTH_STENCIL_ATTACHMENT,
                                       gl.TEXTURE_2D, depth, 0);
    const status = gl.checkFramebufferStatus(gl.FRAMEBUFFER);
    if (status !== gl.FRAMEBUFFER_COMPLETE) {
      throw new Error("framebuffer incomplete: status 0x" + status.toString(16));
    }
    return f;
  }

  // two colour textures (ping-pong for re-encoding) sharing one depth-stencil texture, and
  // an RGBA32F buffer the depth is copied into for readback; cached per size and formats
  function bindTarget(op) {
    const key = [op.width, op.height, op.storage, op.depth_format].join(",");
    if (!targets.has(key)) {
      const [ci, cf, ct] = COLOR[op.storage];
      const depth = texture(DEPTH[op.depth_format][0], "DEPTH_STENCIL",
                            DEPTH[op.depth_format][1], op.width, op.height);
      const textures = [0, 1].map(() => texture(ci, cf, ct, op.width, op.height));
      const fbos = textures.map((t) => framebuffer(t, depth));
      const readTex = texture("RGBA32F", "RGBA", "FLOAT", op.width, op.height);
      targets.set(key, {textures, fbos, depth, readFbo: framebuffer(readTex, null),
                        width: op.width, height: op.height, storage: op.storage});
    }
    target = targets.get(key);
    current = 0;
    gl.bindFramebuffer(gl.FRAMEBUFFER, target.fbos[0]);
  }

  // GL calls recorded in Python: [name, args]; the names are WebGL's (viewport, enable, …)
  function calls(op) {
    for (const [name, args] of op.calls) {
      if (typeof gl[name] !== "function") throw new Error("no WebGL call " + name);
      gl[name](...args);
    }
  }

  function decode(b64, Kind) {
    const bin = atob(b64);
    const bytes = new Uint8Array(bin.length);
    for (let i = 0; i < bin.length; i++) bytes[i] = bin.charCodeAt(i);
    return new Kind(bytes.buffer);
  }

  function encode(view) {
    const bytes = new Uint8Array(view.buffer, view.byteOffset, view.byteLength);
    let s = "";
    for (let i = 0; i < bytes.length; i += 0x8000) {
      s += String.fromCharCode.apply(null, bytes.subarray(i, i + 0x8000));
    }
    return btoa(s);
  }

  function draw(op) {
    const entry = programs.get(op.program);
    gl.useProgram(entry.program);
    setUniforms(entry, op.uniforms);
    const vao = gl.createVertexArray();
    gl.bindVertexArray(vao);
    const buffers = [];
    for (const [name, [data, size]] of Object.entries(op.attributes)) {
      const loc = entry.attributes.get(name);
      if (loc === undefined) continue;
      const b = gl.createBuffer();
      buffers.push(b);
      gl.bindBuffer(gl.ARRAY_BUFFER, b);
      gl.bufferData(gl.ARRAY_BUFFER, decode(data, Float32Array), gl.STATIC_DRAW);
      gl.enableVertexAttribArray(loc);
      gl.vertexAttribPointer(loc, size, gl.FLOAT, false, 0, 0);
    }
    const ibo = gl.createBuffer();
    buffers.push(ibo);
    gl.bindBuffer(gl.ELEMENT_ARRAY_BUFFER, ibo);
    const indices = decode(op.indices, Uint32Array);
    gl.bufferData(gl.ELEMENT_ARRAY_BUFFER, indices, gl.STATIC_DRAW);
    gl.drawElements(gl[op.mode], indices.length, gl.UNSIGNED_INT, 0);
    gl.bindVertexArray(null);
    gl.deleteVertexArray(vao);
    for (const b of buffers) gl.deleteBuffer(b);
  }

  function fullScreen(entry, source, fbo) {
    gl.bindFramebuffer(gl.FRAMEBUFFER, fbo);
    for (const cap of [gl.DEPTH_TEST, gl.STENCIL_TEST, gl.BLEND, gl.CULL_FACE]) gl.disable(cap);
    gl.colorMask(true, true, true, true);
    gl.viewport(0, 0, target.width, target.height);
    gl.useProgram(entry.program);
    gl.activeTexture(gl.TEXTURE0);
    gl.bindTexture(gl.TEXTURE_2D, source);
    gl.drawArrays(gl.TRIANGLES, 0, 3);
    gl.bindTexture(gl.TEXTURE_2D, null);
  }

  // re-encode the colour buffer into the other texture (op.program: the converter)
  function convert(op) {
    const entry = programs.get(op.program);
    gl.useProgram(entry.program);
    setUniforms(entry, op.uniforms);
    const other = 1 - current;
    fullScreen(entry, target.textures[current], target.fbos[other]);
    current = other;
  }

  function readColor() {
    const w = target.width, h = target.height;
    gl.bindFramebuffer(gl.READ_FRAMEBUFFER, target.fbos[current]);
    gl.pixelStorei(gl.PACK_ALIGNMENT, 1);
    const out = target.storage === "float" ? new Float32Array(w * h * 4) : new Uint8Array(w * h * 4);
    gl.readPixels(0, 0, w, h, gl.RGBA, target.storage === "float" ? gl.FLOAT : gl.UNSIGNED_BYTE, out);
    return encode(out);
  }

  function readDepth() {
    const key = "depth-read";
    if (!programs.has(key)) link(key, DEPTH_READ_VS, DEPTH_READ_FS);
    const entry = programs.get(key);
    gl.useProgram(entry.program);
    setUniforms(entry, {u_depth: [0]});
    fullScreen(entry, target.depth, target.readFbo);
    const w = target.width, h = target.height;
    const rgba = new Float32Array(w * h * 4);
    gl.bindFramebuffer(gl.READ_FRAMEBUFFER, target.readFbo);
    gl.readPixels(0, 0, w, h, gl.RGBA, gl.FLOAT, rgba);
    const depth = new Float32Array(w * h);
    for (let i = 0; i < w * h; i++) depth[i] = rgba[4 * i];
    return encode(depth);
  }

  const OPS = {target: bindTarget, calls, draw, convert};
  // the answer once the context is lost (GPU reset, out of memory): Python starts afresh
  const LOST = {ok: false, lost: true, error: "the WebGL context was lost"};

  // a job: {ops: [...], depth: bool}; returns the colour (and depth) bottom-up, base64
  function run(job) {
    try {
      gl.getError();
      for (const op of job.ops) OPS[op.op](op);
      const color = readColor();
      const depth = job.depth ? readDepth() : null;
      // a lost context answers CONTEXT_LOST_WEBGL to getError: ask isContextLost first
      if (gl.isContextLost()) return LOST;
      const err = gl.getError();
      if (err !== gl.NO_ERROR) return {ok: false, error: "WebGL error 0x" + err.toString(16)};
      return {ok: true, color, depth};
    } catch (e) {
      return gl.isContextLost() ? LOST : {ok: false, error: String(e.message || e)};
    }
  }

  function program(op) {
    if (gl.isContextLost()) return LOST;
    try { return {ok: true, ...compile(op)}; } catch (e) {
      return gl.isContextLost() ? LOST : {ok: false, error: String(e.message || e)};
    }
  }

  return {init, run, program};
})();
window.RC = RC;

// The wire form of a layer (rescuemap.viewer.layers.encode_layer): a 16-byte header b"RMV1", uint32 count,
// uint32 total, uint32 0; then count * 3 float32 positions (metres, world frame) and count float32 P(occupied).

// Fetch a binary resource, calling progress(got, total) in bytes at most every 100 ms while it comes in.
export async function fetchBinary(url, progress = () => {}) {
  const res = await fetch(url);
  if (!res.ok) throw new Error(`${url}: HTTP ${res.status}`);
  const total = Number(res.headers.get('Content-Length')) || 0;
  if (!res.body || !total) return new Uint8Array(await res.arrayBuffer()).buffer;
  const buf = new Uint8Array(total);
  const reader = res.body.getReader();
  let got = 0;
  let last = 0;
  for (;;) {
    const { done, value } = await reader.read();
    if (done) break;
    buf.set(value, got);
    got += value.length;
    if (performance.now() - last > 100) {
      last = performance.now();
      progress(got, total);
    }
  }
  if (got !== total) throw new Error(`${url}: got ${got} of ${total} bytes`);
  return buf.buffer;
}

export function parseHeader(buffer) {
  if (buffer.byteLength < 16) throw new Error(`${buffer.byteLength} bytes: no header`);
  const head = new DataView(buffer, 0, 16);
  const magic = String.fromCharCode(head.getUint8(0), head.getUint8(1), head.getUint8(2), head.getUint8(3));
  if (magic !== 'RMV1') throw new Error(`bad magic ${magic}`);
  const count = head.getUint32(4, true);
  const total = head.getUint32(8, true);
  if (buffer.byteLength !== 16 + count * 16) throw new Error(`${buffer.byteLength} bytes for ${count} points`);
  return { count, total };
}

// Zero-copy views of the positions (count * 3) and probabilities (count) of a wire-form buffer.
export function parseLayer(buffer) {
  const { count, total } = parseHeader(buffer);
  return {
    pos: new Float32Array(buffer, 16, count * 3),
    prob: new Float32Array(buffer, 16 + count * 12, count),
    total,
  };
}

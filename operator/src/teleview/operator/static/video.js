// One camera's H.264 as the page decodes it (WebCodecs, optimizeForLatency). The operator server relays
// the vehicle's access units as they come; each is held until the ground says it is due (page/picture:
// the display delay has passed, exactly as for the ground's own decoder), then decoded in order. After a
// gap or a decoder error nothing is decoded until a keyframe, and one is asked for; a page too slow to
// keep up drops the rest of the GOP. No picture is shown that lacks a unit before it.

/** A unit's header, as the server relays it (teleview.operator.video_relay.unit_message). */
/** @typedef {{camera: string, codec: string, seq: number, keyframe: boolean, qp?: number, psnr?: number}} UnitHeader */

/** Decoded units waiting in the decoder beyond which the page is too slow: the GOP's rest is dropped. */
const MAX_DECODE_QUEUE = 6;
/** Units held for their due time beyond which the oldest GOP is dropped (a delay of seconds at 60 fps). */
const MAX_HELD = 900;

/**
 * A unit from the socket: its header and its bytes (null: malformed, counted by the caller).
 * @param {ArrayBuffer} message
 * @returns {{header: UnitHeader, data: Uint8Array} | null}
 */
export function readUnit(message) {
  if (message.byteLength < 4) return null;
  const length = new DataView(message).getUint32(0);
  if (length === 0 || 4 + length > message.byteLength) return null;
  try {
    const header = JSON.parse(new TextDecoder().decode(new Uint8Array(message, 4, length)));
    const ok = typeof header.camera === "string" && Number.isInteger(header.seq) && typeof header.codec === "string";
    return ok ? { header, data: new Uint8Array(message, 4 + length) } : null;
  } catch {
    return null;
  }
}

/**
 * The codec string of an H.264 stream from the sequence parameter set in a keyframe (Annex B), e.g.
 * ``avc1.64001f``; null if the unit has none.
 * @param {Uint8Array} data
 */
export function avcCodec(data) {
  for (let i = 0; i + 7 < data.length; i++) {
    const three = data[i] === 0 && data[i + 1] === 0 && data[i + 2] === 1;
    if (three && (data[i + 3] & 0x1f) === 7) {
      const hex = (/** @type {number} */ b) => b.toString(16).padStart(2, "0");
      return `avc1.${hex(data[i + 4])}${hex(data[i + 5])}${hex(data[i + 6])}`;
    }
  }
  return null;
}

export class CameraStream {
  /**
   * @param {string} camera
   * @param {{picture: (frame: VideoFrame, seq: number) => void, askKeyframe: () => void,
   *          unsupported: (reason: string) => void}} to
   */
  constructor(camera, to) {
    this.camera = camera;
    this.to = to;
    /** @type {{header: UnitHeader, data: Uint8Array}[]} */
    this.held = [];
    this.dueSeq = -1;
    this.lastSeq = -1;
    this.waitingKeyframe = true;
    /** @type {VideoDecoder | null} */
    this.decoder = null;
    /** @type {string | null} */
    this.codec = null;
    this.checking = false;
    this.counts = { units: 0, decoded: 0, dropped: 0, gaps: 0, errors: 0, bytes: 0 };
    /** The newest keyframes taken: their number and when they came (wall clock, ms), for the tests.
     * @type {{seq: number, atMs: number}[]} */
    this.keyframes = [];
    /** The newest unit's coded quality, as its encoder said: QP, PSNR (dB) and its size in bytes.
     * @type {{qp?: number, psnr_db?: number, bytes: number} | null} */
    this.quality = null;
  }

  /** A unit from the relay. @param {UnitHeader} header @param {Uint8Array} data */
  unit(header, data) {
    this.counts.units += 1;
    this.counts.bytes += data.byteLength;
    this.quality = { qp: header.qp, psnr_db: header.psnr, bytes: data.byteLength };
    if (header.codec !== "h264") {
      this.to.unsupported(`${this.camera} is ${header.codec}, which this page does not decode`);
      return;
    }
    const gap = this.lastSeq >= 0 && header.seq !== this.lastSeq + 1;
    if (gap && !header.keyframe) this.resync("gap");
    if (this.waitingKeyframe && !header.keyframe) {
      this.counts.dropped += 1;
      return;
    }
    if (header.keyframe) {
      this.waitingKeyframe = false;
      this.keyframes.push({ seq: header.seq, atMs: performance.timeOrigin + performance.now() });
      if (this.keyframes.length > 16) this.keyframes.shift();
    }
    this.lastSeq = header.seq;
    this.held.push({ header, data });
    if (this.held.length > MAX_HELD) this.resync("held");
    this.pump();
  }

  /** The ground's word that units up to ``seq`` are due. @param {number} seq */
  due(seq) {
    if (seq > this.dueSeq || this.dueSeq - seq > 1000) this.dueSeq = seq;  // a far older one: a restart
    this.pump();
  }

  /**
   * Drop what is held and decode nothing until a keyframe. After a gap, an error or a change of vehicle
   * one is asked for; a page too slow for the stream ("slow", "held") waits for the stream's own next
   * one, as every other viewer and the ground would pay for the keyframes it asked for.
   * @param {string} why
   */
  resync(why) {
    if (why === "gap") this.counts.gaps += 1;
    this.counts.dropped += this.held.length;
    this.held = [];
    this.waitingKeyframe = true;
    this.lastSeq = -1;
    if (why !== "slow" && why !== "held") this.to.askKeyframe();
  }

  pump() {
    if (this.checking) return;
    while (this.held.length && this.held[0].header.seq <= this.dueSeq) {
      const unit = this.held[0];
      if (!this.decoder || this.decoder.state !== "configured") {
        if (!unit.header.keyframe) { this.held.shift(); this.counts.dropped += 1; continue; }
        this.configure(unit.data);
        return;  // decoding goes on once the configuration is known to work
      }
      if (this.decoder.decodeQueueSize > MAX_DECODE_QUEUE) {  // behind: the rest of the GOP is dropped
        this.decoder.reset();
        this.resync("slow");
        return;
      }
      this.held.shift();
      this.decoder.decode(new EncodedVideoChunk({ type: unit.header.keyframe ? "key" : "delta",
        timestamp: unit.header.seq, data: unit.data }));
    }
  }

  /** A decoder for the stream's codec (from the keyframe's parameter sets), if this browser has one.
   * @param {Uint8Array} keyframe */
  configure(keyframe) {
    const codec = avcCodec(keyframe);
    if (!codec) { this.held.shift(); this.counts.errors += 1; return; }
    /** @type {VideoDecoderConfig} */
    const config = { codec, optimizeForLatency: true };
    this.checking = true;
    VideoDecoder.isConfigSupported(config).then((support) => {
      this.checking = false;
      if (!support.supported) { this.to.unsupported(`this browser does not decode ${codec}`); return; }
      this.decoder = new VideoDecoder({
        output: (frame) => { this.counts.decoded += 1; this.to.picture(frame, frame.timestamp); },
        error: () => { this.counts.errors += 1; this.decoder = null; this.resync("error"); },
      });
      this.decoder.configure(config);
      this.codec = codec;
      this.pump();
    }, (error) => { this.checking = false; this.to.unsupported(`${codec}: ${error}`); });
  }

  close() {
    if (this.decoder && this.decoder.state !== "closed") this.decoder.close();
    this.decoder = null;
    this.held = [];
  }
}

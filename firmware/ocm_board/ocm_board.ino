// OCM/1 reference board firmware (docs/protocol.md) for Arduino-class boards.
//
// Built for an Arduino Uno (ATmega328P, 16 MHz) by `make firmware` and run in simavr by
// `make test-firmware` (firmware/README.md). Everything that depends on the board's
// analog hardware is in the "hardware adaptation" section; the protocol part below it
// is portable C++ (no heap, no String, no float formatting).

#include <Arduino.h>
#include <string.h>
#ifdef __AVR__
#include <avr/sleep.h>
#include <avr/wdt.h>
#endif

// ------------------------------------------------------------------ configuration

static const uint32_t BAUD = 115200;
static const uint8_t N_PRESSURE = 3;               // 1..9
static const uint8_t N_HALL = 3;                   // 1..9
static const uint32_t SAMPLE_PERIOD_US = 10000;    // SENS at 100 Hz
static const uint32_t WATCHDOG_US = 250000;        // protocol watchdog, 250 ms
#ifndef OCM_VERSION
#define OCM_VERSION "OCM/1"                        // the protocol this board speaks
#endif

// ------------------------------------------------------------------ hardware adaptation
//
// Command path assumed: PWM (or DAC) 0..OUT_FULL_SCALE, RC-filtered, amplified x2 to
// 0..10 V at the regulator input. Inputs: analogRead over 0..ADC_REF_MV; the 1-5 V
// monitor and the Hall sensors are wired so that 0..5 V reaches the ADC (dividers on
// 3.3 V boards: scale INPUT_SCALE_NUM/DEN accordingly).
//
#if defined(__AVR_ATmega2560__)
// Mega 2560: commands on pins 6, 7, 8 (OC4A, OC4B, OC4C), timer 4 as a 14-bit
// phase-correct PWM (mode 10, TOP = ICR4 = 16383, no prescaler: 488 Hz): steps of
// 0.61 mV at the regulator, 0.03 kPa on a 0.5 MPa unit.
static const uint8_t CMD_PINS[N_PRESSURE] = {6, 7, 8};
static const uint32_t OUT_FULL_SCALE = 16383;
static volatile uint16_t *const CMD_OCR[N_PRESSURE] = {&OCR4A, &OCR4B, &OCR4C};

static void setupOutputs() {
  for (uint8_t ch = 0; ch < N_PRESSURE; ch++) { *CMD_OCR[ch] = 0; pinMode(CMD_PINS[ch], OUTPUT); }
  ICR4 = OUT_FULL_SCALE;
  TCCR4A = _BV(COM4A1) | _BV(COM4B1) | _BV(COM4C1) | _BV(WGM41);
  TCCR4B = _BV(WGM43) | _BV(CS40);
}

static void writeCommand_mV(uint8_t ch, uint16_t mv) {
  *CMD_OCR[ch] = (uint16_t)(((uint32_t)mv * OUT_FULL_SCALE + 5000u) / 10000u);
}
#else
// Uno: commands on pins 3 (OC2B), 9 (OC1A), 10 (OC1B) through analogWrite. The core
// runs timers 1 and 2 in phase-correct 8-bit PWM, duty = value / 255, at 490 Hz. Pins 5
// and 6 (timer 0) are fast PWM, duty = (value + 1) / 256, so one command would give two
// different voltages on the two timers; timer 0 also clocks micros(). 8 bits are steps
// of 39 mV, 2 kPa on a 0.5 MPa regulator: too coarse for pressures of a few 10 kPa
// (docs/hardware.md, "Firmware in the loop"); use the Mega or a DAC there.
static const uint8_t CMD_PINS[N_PRESSURE] = {3, 9, 10};
static const uint32_t OUT_FULL_SCALE = 255;   // analogWrite range (8-bit PWM on AVR)

static void setupOutputs() {}

// Nearest PWM step: 0 and 10000 mV are exact (pin low / high).
static void writeCommand_mV(uint8_t ch, uint16_t mv) {
  analogWrite(CMD_PINS[ch], ((uint32_t)mv * OUT_FULL_SCALE + 5000u) / 10000u);
}
#endif

static const uint8_t MON_PINS[N_PRESSURE] = {A0, A1, A2};
static const uint8_t HALL_PINS[N_HALL] = {A3, A4, A5};
static const uint32_t ADC_STEPS = 1024;       // analogRead: code = floor(V * 1024 / V_ref)
static const uint32_t ADC_REF_MV = 5000;      // ADC reference
static const uint32_t INPUT_SCALE_NUM = 1;    // input divider: volts at the connector =
static const uint32_t INPUT_SCALE_DEN = 1;    //   volts at the ADC * NUM / DEN

// The middle of the code's voltage interval [code, code + 1) * V_ref / 1024: at most half
// a step (2.4 mV at 5 V) from the input, where code * V_ref / 1023 is up to 4.9 mV high.
static uint16_t readInput_mV(uint8_t pin) {
  uint32_t mv = ((uint32_t)analogRead(pin) * 2 + 1) * ADC_REF_MV * INPUT_SCALE_NUM /
                (2 * ADC_STEPS * INPUT_SCALE_DEN);
  return mv > 5000u ? 5000u : (uint16_t)mv;  // the wire range is 0..5000 mV
}

// ------------------------------------------------------------------ protocol constants

static const uint8_t MAX_LINE = 128;           // '$' .. checksum, terminator excluded
static const uint8_t MAX_FIELDS = 1 + 1 + 9;   // TYPE, seq, 9 channels
static const uint16_t CMD_MAX_MV = 10000;
static const uint32_t SEQ_MAX = 65535;

enum ErrorCode : uint8_t {
  ERR_CHECKSUM = 1, ERR_SYNTAX = 2, ERR_UNKNOWN_TYPE = 3, ERR_FIELD_COUNT = 4,
  ERR_RANGE = 5, ERR_WATCHDOG = 6, ERR_TRIPPED = 7, ERR_FAULT = 8,
};
static const char *const ERROR_TEXT[] = {
  "", "checksum", "syntax", "unknown_type", "field_count", "range", "watchdog", "tripped", "fault",
};

enum State : uint8_t { VENTED, ARMED, TRIPPED };
static const char *const STATE_NAME[] = {"VENTED", "ARMED", "TRIPPED"};

static State state = VENTED;
static uint64_t lastValidHostUs = 0;
static uint64_t nextSampleUs = 0;
static uint16_t sampleSeq = 0;

// ------------------------------------------------------------------ time

// Microseconds since reset as a 64-bit count (micros() wraps every 71.6 minutes).
// Called on every loop pass, so no wrap is ever missed.
static uint64_t nowUs() {
  static uint32_t last = 0;
  static uint32_t high = 0;
  uint32_t t = micros();
  if (t < last) high++;
  last = t;
  return ((uint64_t)high << 32) | t;
}

// ------------------------------------------------------------------ output lines

static uint8_t crc8(const char *s, size_t n) {
  uint8_t crc = 0x00;
  for (size_t i = 0; i < n; i++) {
    crc ^= (uint8_t)s[i];
    for (uint8_t bit = 0; bit < 8; bit++)
      crc = (crc & 0x80) ? (uint8_t)((crc << 1) ^ 0x07) : (uint8_t)(crc << 1);
  }
  return crc;
}

// A message body under construction: TYPE and ",field" appends, then send().
struct Body {
  char text[MAX_LINE];
  uint8_t len = 0;

  void put(const char *s) {
    while (*s && len < sizeof(text) - 1) text[len++] = *s++;
  }
  void field(const char *s) { put(","); put(s); }
  // Decimal digits with 32-bit divisions: avr-gcc's 64-bit division is a software loop
  // of ~1500 cycles, and one per digit made formatting a SENS line take ~2 ms. A value
  // of 2^32 or more (board time after 71.6 minutes) is split once at 10^9.
  void field(uint64_t v) {
    char digits[21];
    uint8_t i = sizeof(digits) - 1;
    digits[i] = '\0';
    uint32_t high = 0, low = (uint32_t)v;
    if (v >> 32) {
      high = (uint32_t)(v / 1000000000u);  // < 10^6 for any board time
      low = (uint32_t)(v - (uint64_t)high * 1000000000u);
    }
    do { digits[--i] = (char)('0' + low % 10); low /= 10; } while (low || (high && i > 11));
    while (high) { digits[--i] = (char)('0' + high % 10); high /= 10; }
    field(&digits[i]);
  }
  void send() {
    static const char HEX_DIGITS[] = "0123456789ABCDEF";
    uint8_t crc = crc8(text, len);
    Serial.write('$');
    Serial.write((const uint8_t *)text, len);
    Serial.write('*');
    Serial.write(HEX_DIGITS[crc >> 4]);
    Serial.write(HEX_DIGITS[crc & 0x0F]);
    Serial.write('\n');
  }
};

static void sendError(uint8_t code) {
  Body b; b.put("ERR"); b.field((uint64_t)code); b.field(ERROR_TEXT[code]); b.send();
}

static void sendHeartbeat() {
  Body b; b.put("HB"); b.field(nowUs()); b.field(STATE_NAME[state]); b.send();
}

static void sendHello() {
  Body b; b.put("HELLO"); b.field(OCM_VERSION);
  b.field((uint64_t)N_PRESSURE); b.field((uint64_t)N_HALL); b.send();
}

static void ventAll() {
  for (uint8_t ch = 0; ch < N_PRESSURE; ch++) writeCommand_mV(ch, 0);
}

static void service();

// One SENS line. The host lines and the watchdog are served after every conversion: a
// sample takes ~1.8 ms on a 16 MHz AVR (six 104 us conversions, formatting, CRC), more
// than the 1 ms in which a VENT or a trip must reach the outputs.
static void sendSample() {
  Body b; b.put("SENS"); b.field(nowUs()); b.field((uint64_t)sampleSeq++);
  for (uint8_t i = 0; i < N_HALL; i++) { b.field((uint64_t)readInput_mV(HALL_PINS[i])); service(); }
  for (uint8_t i = 0; i < N_PRESSURE; i++) { b.field((uint64_t)readInput_mV(MON_PINS[i])); service(); }
  b.send();
}

// ------------------------------------------------------------------ input lines

// 0 if token is a decimal integer in 0..max (stored in *out), else the ERR code:
// syntax for anything but [-]digits, range for a sign or a value above max.
static uint8_t parseUint(const char *token, uint32_t max, uint32_t *out) {
  const char *p = token;
  bool negative = (*p == '-');
  if (negative) p++;
  if (*p == '\0') return ERR_SYNTAX;
  uint32_t value = 0;
  bool tooBig = false;
  for (; *p; p++) {
    if (*p < '0' || *p > '9') return ERR_SYNTAX;
    if (!tooBig) {  // stop accumulating past max: no uint32 overflow for max < 4e8
      value = value * 10 + (uint32_t)(*p - '0');
      tooBig = value > max;
    }
  }
  if (negative || tooBig) return ERR_RANGE;
  *out = value;
  return 0;
}

static bool isUpperHex(char c) { return (c >= '0' && c <= '9') || (c >= 'A' && c <= 'F'); }
static uint8_t hexValue(char c) { return c <= '9' ? c - '0' : c - 'A' + 10; }

// Validates one complete line (terminator stripped) and acts on it. Any rejection is
// answered with ERR and changes nothing else (docs/protocol.md, section 8).
static void handleLine(char *line, uint8_t len) {
  if (len == 0) return;  // empty lines are ignored
  for (uint8_t i = 0; i < len; i++)
    if (line[i] < 0x20 || line[i] > 0x7E) { sendError(ERR_SYNTAX); return; }
  // framing: $BODY*CC with no '$' or '*' inside BODY
  if (len < 4 || line[0] != '$' || line[len - 3] != '*' ||
      !isUpperHex(line[len - 2]) || !isUpperHex(line[len - 1])) { sendError(ERR_SYNTAX); return; }
  char *body = line + 1;
  uint8_t bodyLen = len - 4;
  for (uint8_t i = 0; i < bodyLen; i++)
    if (body[i] == '$' || body[i] == '*') { sendError(ERR_SYNTAX); return; }
  uint8_t check = (uint8_t)(hexValue(line[len - 2]) << 4 | hexValue(line[len - 1]));
  if (crc8(body, bodyLen) != check) { sendError(ERR_CHECKSUM); return; }
  body[bodyLen] = '\0';

  // split into TYPE and fields (in place); count beyond MAX_FIELDS without storing
  char *fields[MAX_FIELDS];
  uint8_t n = 0;
  char *start = body;
  for (char *p = body;; p++) {
    if (*p == ',' || *p == '\0') {
      bool end = (*p == '\0');
      *p = '\0';
      if (n < MAX_FIELDS) fields[n] = start;
      n++;
      start = p + 1;
      if (end) break;
    }
  }
  const char *type = fields[0];
  uint8_t expected;
  if (!strcmp(type, "HELLO") || !strcmp(type, "VENT") || !strcmp(type, "PING")) expected = 1;
  else if (!strcmp(type, "SET")) expected = 2 + N_PRESSURE;
  else { sendError(ERR_UNKNOWN_TYPE); return; }
  if (n != expected) { sendError(ERR_FIELD_COUNT); return; }

  if (!strcmp(type, "SET")) {
    uint32_t seq, mv[N_PRESSURE];
    uint8_t err = parseUint(fields[1], SEQ_MAX, &seq);
    for (uint8_t ch = 0; ch < N_PRESSURE && !err; ch++) err = parseUint(fields[2 + ch], CMD_MAX_MV, &mv[ch]);
    if (err) { sendError(err); return; }
    lastValidHostUs = nowUs();
    if (state == TRIPPED) { sendError(ERR_TRIPPED); return; }
    for (uint8_t ch = 0; ch < N_PRESSURE; ch++) writeCommand_mV(ch, (uint16_t)mv[ch]);
    state = ARMED;
    Body b; b.put("ACK"); b.field((uint64_t)seq); b.send();
    return;
  }
  lastValidHostUs = nowUs();
  if (!strcmp(type, "HELLO")) {
    if (state == TRIPPED) state = VENTED;
    sendHello();
  } else if (!strcmp(type, "VENT")) {
    ventAll();
    if (state == ARMED) state = VENTED;
    sendHeartbeat();
  } else {  // PING
    sendHeartbeat();
  }
}

// Line assembly with bounded memory: a line longer than MAX_LINE (+ a '\r') is dropped
// up to its '\n' and answered with ERR syntax.
static void onByte(char c) {
  static char line[MAX_LINE + 2];
  static uint8_t len = 0;
  static bool overflow = false;
  if (c == '\n') {
    if (len > 0 && line[len - 1] == '\r') len--;
    if (overflow || len > MAX_LINE) sendError(ERR_SYNTAX);
    else handleLine(line, len);
    len = 0;
    overflow = false;
  } else if (!overflow) {
    if (len >= MAX_LINE + 1) overflow = true;
    else line[len++] = c;
  }
}

// ------------------------------------------------------------------ main loop

#ifdef __AVR__
// Idle sleep between events: the loop runs on every interrupt (a received or sent
// byte, timer 0's overflow and, set up here, its compare match A half a period later),
// so at least every 0.51 ms. Serving host lines and the watchdog stays within 1 ms, and
// the CPU (and a simulator of it) idles instead of spinning.
ISR(TIMER0_COMPA_vect) {}

static void idle() {
  cli();
  if (Serial.available() == 0) {
    set_sleep_mode(SLEEP_MODE_IDLE);
    sleep_enable();
    sei();  // the instruction after sei runs before any interrupt: no lost wake-up
    sleep_cpu();
    sleep_disable();
  }
  sei();
}
#else
static void idle() {}
#endif

void setup() {
  ventAll();  // first thing: hardware must already be at 0 V, make sure of it
  setupOutputs();
  Serial.begin(BAUD);
#ifdef __AVR__
  OCR0A = 128;             // timer 0 (micros) compare A: a second wake-up per 1.024 ms
  TIMSK0 |= _BV(OCIE0A);
  wdt_enable(WDTO_250MS);  // hung firmware -> MCU reset -> outputs back to 0 V
#endif
  nextSampleUs = nowUs();
}

// What must happen within 1 ms (docs/protocol.md section 7): host lines and the
// protocol watchdog.
static void service() {
  while (Serial.available() > 0) onByte((char)Serial.read());
  if (state == ARMED && nowUs() - lastValidHostUs > WATCHDOG_US) {
    ventAll();
    state = TRIPPED;
    sendError(ERR_WATCHDOG);
    sendHeartbeat();
  }
}

void loop() {
#ifdef __AVR__
  wdt_reset();
#endif
  idle();
  service();
  uint64_t now = nowUs();
  if (now >= nextSampleUs) {
    sendSample();
    nextSampleUs += SAMPLE_PERIOD_US;
    if (nextSampleUs < now) nextSampleUs = now + SAMPLE_PERIOD_US;  // fell behind: skip
  }
}

// ocm_sim: runs the board firmware (an AVR .elf) in simavr, with its UART on a
// pseudo-terminal, its ADC inputs fed and its PWM outputs reported over stdin/stdout.
//
//   ocm_sim [--mcu atmega328p|atmega2560] [--freq 16000000] [--baud 115200] [--speed 1.0]
//           [--pins 3,9,10 (Uno) | 6,7,8 (Mega)] [--tick-us 10000] [--link PATH] firmware.elf
//
// stdout (one event per line, times in AVR cycles since reset; F_CPU in READY):
//   READY <pty path> <f_cpu>       the UART's pseudo-terminal; the AVR is running
//   RX <cycle> <line>              a host line whose terminator reached the AVR's RX pin
//   TX <cycle> <line>              a board line whose terminator the AVR wrote to UDR
//   OUT <cycle> <mV> <mV> ...      the regulator commands changed (PWM duty x full scale,
//                                  3 decimals; -1: a timer mode not modelled)
//   T <cycle>                      every --tick-us of simulated time
//   DROP <cycle> <n>               n bytes to the pty dropped (nobody reads it)
//   END <cycle> <reason>           the simulation stopped
//   AT <cycle>                     (lockstep) the AVR holds at <cycle>, its limit or an
//                                  instruction past it, until the next RUN
// stdin:
//   IN <ch> <mV>                   ADC channel ch (0..7) sees mV (float) from now on
//   RUN <cycle> <bytes>            (lockstep) run to <cycle> once <bytes> host bytes in all
//                                  have been read from the pty; then report AT and hold
//   QUIT
//
// Time: the AVR runs on its own cycle count. With --speed s > 0 simulated time is held
// at most s x the wall time since start (never ahead of a real board at s = 1); it may
// fall behind on a loaded machine. --speed 0 runs free. Every measurement made through
// this harness is in AVR cycles, so it does not depend on how fast the host machine is.
// Lockstep: from the first RUN on, the AVR advances only as far as it is told, so a host
// that runs its own clock on the AVR's (firmware/sim/fwtwin.py) sees a board that waits
// for it, however slow the simulation or the machine; before the first RUN it runs as
// with --speed (so that a host can open the port and handshake).
//
// What is modelled and what is not (docs/hardware.md, "Firmware in the loop"):
// * Host bytes enter the AVR's UART one per UART frame (10 bits at --baud), in order, as
//   on a wire; simavr raises RXC one frame after each byte.
// * The ADC follows the datasheet transfer function code = floor(V_in * 1024 / V_ref),
//   clamped to 1023, with V_ref = AVCC = 5 V: the harness computes the code and hands
//   it to simavr's ADC (which scales by 1023 / V_ref) with V_ref set to 1023 "mV" so
//   that its conversion passes the code through unchanged. No noise, no settling.
// * Outputs are PWM duty cycles computed from the timer registers (phase-correct or
//   fast PWM, 8-bit or TOP = ICR on 16-bit timers, non-inverting or inverting, or the plain pin level when the compare
//   output is disconnected) times --full-mV (10 000 mV: the RC filter and the x2 stage
//   of the reference circuit). No ripple, no filter delay.

#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <poll.h>
#include <pty.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include "avr_adc.h"
#include "avr_uart.h"
#include "sim_avr.h"
#include "sim_elf.h"

#define MAX_OUT 6
#define QUEUE 8192
#define LINE 512

static avr_t *avr;
static FILE *evt;
static uint32_t f_cpu = 16000000;
static uint32_t byte_cycles;
static double full_mV = 10000.0;
static double vref_mV = 5000.0;

// ------------------------------------------------------------------ PWM outputs

// One PWM pin: its timer's registers (data-space addresses; 0: the timer has none).
struct pwm_pin {
  int pin;
  uint16_t tccra, tccrb, ocr, ocrh, icr, port, ddr;
  uint8_t bit;        // port bit
  uint8_t com_shift;  // COMnA: 6, COMnB: 4, COMnC: 2
  uint8_t wide;       // 16-bit timer (WGM13:12 in TCCRnB bits 4:3)
};

static const struct pwm_pin UNO_PWM[] = {
    {3, 0xB0, 0xB1, 0xB4, 0, 0, 0x2B, 0x2A, 3, 4, 0},         // OC2B, PD3
    {5, 0x44, 0x45, 0x48, 0, 0, 0x2B, 0x2A, 5, 4, 0},         // OC0B, PD5
    {6, 0x44, 0x45, 0x47, 0, 0, 0x2B, 0x2A, 6, 6, 0},         // OC0A, PD6
    {9, 0x80, 0x81, 0x88, 0x89, 0x86, 0x25, 0x24, 1, 6, 1},   // OC1A, PB1
    {10, 0x80, 0x81, 0x8A, 0x8B, 0x86, 0x25, 0x24, 2, 4, 1},  // OC1B, PB2
    {11, 0xB0, 0xB1, 0xB3, 0, 0, 0x25, 0x24, 3, 6, 0},        // OC2A, PB3
};

static const struct pwm_pin MEGA_PWM[] = {
    {6, 0xA0, 0xA1, 0xA8, 0xA9, 0xA6, 0x102, 0x101, 3, 6, 1},  // OC4A, PH3
    {7, 0xA0, 0xA1, 0xAA, 0xAB, 0xA6, 0x102, 0x101, 4, 4, 1},  // OC4B, PH4
    {8, 0xA0, 0xA1, 0xAC, 0xAD, 0xA6, 0x102, 0x101, 5, 2, 1},  // OC4C, PH5
};

static const struct pwm_pin *out_pins[MAX_OUT];
static int n_out = 0;
static double out_mV[MAX_OUT];

static unsigned reg16(uint16_t lo) {  // a 16-bit register pair: low byte, high byte above
  return lo ? avr->data[lo] | (avr->data[lo + 1] << 8) : 0;
}

// Mean pin level (0..1) of one PWM pin from the registers, or -1 for a timer mode this
// harness does not model.
static double pin_duty(const struct pwm_pin *p) {
  uint8_t *d = avr->data;
  int com = (d[p->tccra] >> p->com_shift) & 3;
  if (com < 2) {  // compare output disconnected: the port bit drives the pin
    if (!(d[p->ddr] & (1 << p->bit))) return 0.0;  // input: pulled down to 0 V
    return (d[p->port] & (1 << p->bit)) ? 1.0 : 0.0;
  }
  int wgm = (d[p->tccra] & 3) | (p->wide ? ((d[p->tccrb] >> 3) & 3) << 2 : ((d[p->tccrb] >> 3) & 1) << 2);
  unsigned ocr = p->ocrh ? reg16(p->ocr) : d[p->ocr], top;
  double duty;
  if (wgm == 1) duty = (ocr > 255 ? 255 : ocr) / 255.0;           // phase-correct 8-bit
  else if ((!p->wide && wgm == 3) || (p->wide && wgm == 5))
    duty = ((ocr > 255 ? 255 : ocr) + 1) / 256.0;                  // fast 8-bit
  else if (p->wide && wgm == 10 && (top = reg16(p->icr)) > 0)
    duty = ocr >= top ? 1.0 : ocr / (double)top;                  // phase-correct, TOP = ICR
  else if (p->wide && wgm == 14 && (top = reg16(p->icr)) > 0)
    duty = ocr >= top ? 1.0 : (ocr + 1) / (double)(top + 1);      // fast, TOP = ICR
  else return -1.0;
  if (duty > 1.0) duty = 1.0;
  return com == 3 ? 1.0 - duty : duty;
}

#define SNAP 10
static uint8_t out_regs[MAX_OUT * SNAP];  // the registers the outputs were computed from

// Recomputes the outputs only when one of their registers changed (a byte compare every
// microsecond: simavr's few chained write-hook slots cannot watch all these registers). A 16-bit
// register is written high byte first; the AVR latches both with the low byte (TEMP
// register), simavr stores the high byte at once: a change of high bytes alone waits one
// more check for the low byte, so no half-written value is reported.
static int outputs_changed(void) {
  static int deferred = 0;
  int changed = 0, high_only = 0;
  for (int i = 0; i < n_out; i++) {
    const struct pwm_pin *p = out_pins[i];
    const uint16_t at[SNAP] = {p->tccra, p->tccrb, p->ocr, p->ocrh, p->icr, p->icr ? p->icr + 1 : 0, p->port, p->ddr, 0, 0};
    uint8_t now[SNAP];
    for (int k = 0; k < SNAP; k++) now[k] = at[k] ? avr->data[at[k]] : 0;
    const uint8_t *was = &out_regs[SNAP * i];
    for (int k = 0; k < SNAP; k++)
      if (now[k] != was[k]) {
        if (k == 3 || k == 5) high_only = 1;
        else changed = 1;
      }
  }
  if (!changed && high_only && !deferred) {
    deferred = 1;
    return 0;
  }
  deferred = 0;
  if (!changed && !high_only) return 0;
  for (int i = 0; i < n_out; i++) {
    const struct pwm_pin *p = out_pins[i];
    const uint16_t at[SNAP] = {p->tccra, p->tccrb, p->ocr, p->ocrh, p->icr, p->icr ? p->icr + 1 : 0, p->port, p->ddr, 0, 0};
    for (int k = 0; k < SNAP; k++) out_regs[SNAP * i + k] = at[k] ? avr->data[at[k]] : 0;
  }
  return 1;
}

static void check_outputs(void) {
  if (!outputs_changed()) return;
  double now[MAX_OUT];
  int changed = 0;
  for (int i = 0; i < n_out; i++) {
    double duty = pin_duty(out_pins[i]);
    now[i] = duty < 0 ? -1.0 : round(duty * full_mV * 1000.0) / 1000.0;
    if (now[i] != out_mV[i]) changed = 1;
  }
  if (!changed) return;
  fprintf(evt, "OUT %llu", (unsigned long long)avr->cycle);
  for (int i = 0; i < n_out; i++) {
    out_mV[i] = now[i];
    fprintf(evt, " %.3f", now[i]);
  }
  fputc('\n', evt);
}

// ------------------------------------------------------------------ UART <-> pty

static int pty_master = -1;
static uint8_t rxq[QUEUE];             // host bytes not yet on the AVR's RX pin
static unsigned rxq_head, rxq_len;
static char rx_line[LINE];
static unsigned rx_len;
static char tx_line[LINE];
static unsigned tx_len;
static int uart_xoff;
static int feeding;                    // the byte timer is scheduled
static unsigned long long dropped;
static avr_irq_t *uart_in;
static unsigned long long bytes_read;  // host bytes read from the pty in all
static int lockstep;                   // a RUN has arrived: the AVR runs only to run_limit
static avr_cycle_count_t run_limit;
static unsigned long long run_bytes;   // ... and only once this many host bytes were read
static int at_reported;

static void put_line(const char *tag, avr_cycle_count_t when, const char *text, unsigned n) {
  fprintf(evt, "%s %llu ", tag, (unsigned long long)when);
  for (unsigned i = 0; i < n; i++) {
    unsigned char c = (unsigned char)text[i];
    if (c >= 0x20 && c <= 0x7E) fputc(c, evt);
    else fprintf(evt, "\\x%02X", c);
  }
  fputc('\n', evt);
}

// UART frame timer: one host byte enters the UART per frame time, as on a wire.
static avr_cycle_count_t feed_byte(avr_t *a, avr_cycle_count_t when, void *param) {
  (void)a;
  (void)param;
  if (rxq_len == 0 || uart_xoff) {
    feeding = 0;
    return 0;
  }
  uint8_t c = rxq[rxq_head];
  rxq_head = (rxq_head + 1) % QUEUE;
  rxq_len--;
  avr_raise_irq(uart_in, c);
  // simavr raises RXC one frame after the byte enters: that is when it has arrived.
  if (c == '\n') {
    put_line("RX", when + byte_cycles, rx_line, rx_len);
    rx_len = 0;
  } else if (rx_len < LINE) {
    rx_line[rx_len++] = (char)c;
  }
  return when + byte_cycles;
}

static void start_feeding(void) {
  if (feeding || rxq_len == 0 || uart_xoff) return;
  feeding = 1;
  avr_cycle_timer_register(avr, 1, feed_byte, NULL);
}

static void on_uart_out(struct avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq;
  (void)param;
  uint8_t c = (uint8_t)value;
  if (write(pty_master, &c, 1) != 1) dropped++;
  if (c == '\n') {
    put_line("TX", avr->cycle, tx_line, tx_len);
    tx_len = 0;
    if (dropped) {
      fprintf(evt, "DROP %llu %llu\n", (unsigned long long)avr->cycle, dropped);
      dropped = 0;
    }
  } else if (tx_len < LINE) {
    tx_line[tx_len++] = (char)c;
  }
}

static void on_xon(struct avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq;
  (void)param;
  (void)value;
  uart_xoff = 0;
  start_feeding();
}

static void on_xoff(struct avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq;
  (void)param;
  uart_xoff = value != 0;
}

static void read_pty(void) {
  uint8_t buf[512];
  for (;;) {
    size_t room = QUEUE - rxq_len;
    if (room == 0) break;
    ssize_t n = read(pty_master, buf, room < sizeof buf ? room : sizeof buf);
    if (n <= 0) break;
    bytes_read += (unsigned long long)n;
    for (ssize_t i = 0; i < n; i++) rxq[(rxq_head + rxq_len++) % QUEUE] = buf[i];
  }
  start_feeding();
}

// ------------------------------------------------------------------ stdin commands

static avr_irq_t *adc_in[8];
static char cmd[LINE];
static unsigned cmd_len;

static int run_command(const char *line) {
  int ch;
  double mv;
  unsigned long long cyc, nbytes;
  if (!strcmp(line, "QUIT")) return 1;
  if (sscanf(line, "RUN %llu %llu", &cyc, &nbytes) == 2) {
    lockstep = 1;
    run_limit = (avr_cycle_count_t)cyc;
    run_bytes = nbytes;
    at_reported = 0;
    return 0;
  }
  if (sscanf(line, "IN %d %lf", &ch, &mv) == 2 && ch >= 0 && ch < 8 && isfinite(mv)) {
    double code = floor((mv < 0 ? 0 : mv) * 1024.0 / vref_mV);
    avr_raise_irq(adc_in[ch], code > 1023 ? 1023 : (uint32_t)code);
    return 0;
  }
  fprintf(stderr, "ocm_sim: bad command %s (allowed: IN <ch 0..7> <mV>, RUN <cycle> <bytes>, QUIT)\n", line);
  return 0;
}

// 1 on QUIT or end of input.
static int read_stdin(void) {
  char buf[512];
  ssize_t n = read(0, buf, sizeof buf);
  if (n == 0) return 1;
  if (n < 0) return 0;
  for (ssize_t i = 0; i < n; i++) {
    if (buf[i] == '\n') {
      cmd[cmd_len] = '\0';
      cmd_len = 0;
      if (run_command(cmd)) return 1;
    } else if (cmd_len < LINE - 1) {
      cmd[cmd_len++] = buf[i];
    }
  }
  return 0;
}

// ------------------------------------------------------------------ main

// simavr's own sleep callback usleep()s the sleeping time, which on Linux overshoots
// by ~0.1 ms a call and would slow an idling AVR below real time; the cycle count
// advances over the sleep anyway, and the main loop paces simulated time.
static void skip_sleep(avr_t *a, avr_cycle_count_t how_long) {
  (void)a;
  (void)how_long;
}

static double wall_s(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return ts.tv_sec + ts.tv_nsec * 1e-9;
}

static void usage(void) {
  fprintf(stderr,
          "usage: ocm_sim [--mcu NAME] [--freq HZ] [--baud BAUD] [--speed S] [--pins 3,9,10]\n"
          "               [--tick-us US] [--full-mV MV] [--link PATH] firmware.elf\n");
  exit(2);
}

int main(int argc, char **argv) {
  const char *mcu = "atmega328p", *elf = NULL, *link = NULL, *pins = NULL;
  uint32_t baud = 115200;
  double speed = 1.0, tick_us = 10000;
  for (int i = 1; i < argc; i++) {
    if (!strcmp(argv[i], "--mcu") && i + 1 < argc) mcu = argv[++i];
    else if (!strcmp(argv[i], "--freq") && i + 1 < argc) f_cpu = strtoul(argv[++i], NULL, 10);
    else if (!strcmp(argv[i], "--baud") && i + 1 < argc) baud = strtoul(argv[++i], NULL, 10);
    else if (!strcmp(argv[i], "--speed") && i + 1 < argc) speed = atof(argv[++i]);
    else if (!strcmp(argv[i], "--pins") && i + 1 < argc) pins = argv[++i];
    else if (!strcmp(argv[i], "--tick-us") && i + 1 < argc) tick_us = atof(argv[++i]);
    else if (!strcmp(argv[i], "--full-mV") && i + 1 < argc) full_mV = atof(argv[++i]);
    else if (!strcmp(argv[i], "--link") && i + 1 < argc) link = argv[++i];
    else if (argv[i][0] == '-' || elf) usage();
    else elf = argv[i];
  }
  if (!elf || baud == 0 || f_cpu == 0 || speed < 0 || tick_us <= 0) usage();
  int mega = !strcmp(mcu, "atmega2560");
  if (!pins) pins = mega ? "6,7,8" : "3,9,10";  // the sketch's command pins
  const struct pwm_pin *table = mega ? MEGA_PWM : UNO_PWM;
  size_t n_table = mega ? sizeof MEGA_PWM / sizeof MEGA_PWM[0] : sizeof UNO_PWM / sizeof UNO_PWM[0];
  if (!mega && strcmp(mcu, "atmega328p")) { fprintf(stderr, "ocm_sim: --mcu %s: allowed atmega328p, atmega2560\n", mcu); return 2; }
  for (const char *p = pins; *p;) {
    int pin = (int)strtol(p, (char **)&p, 10), found = 0;
    for (size_t k = 0; k < n_table; k++)
      if (table[k].pin == pin && n_out < MAX_OUT) { out_pins[n_out++] = &table[k]; found = 1; }
    if (!found) {
      fprintf(stderr, "ocm_sim: --pins: %d is not a modelled PWM pin of the %s (%s)\n", pin, mcu,
              mega ? "6, 7, 8" : "3, 5, 6, 9, 10, 11");
      return 2;
    }
    if (*p == ',') p++;
    else if (*p) usage();
  }
  byte_cycles = (uint32_t)((uint64_t)f_cpu * 10 / baud);

  // Events on the original stdout; simavr's own printf output goes to stderr.
  evt = fdopen(dup(1), "w");
  setvbuf(evt, NULL, _IOLBF, 0);
  dup2(2, 1);

  elf_firmware_t fw;
  memset(&fw, 0, sizeof fw);
  if (elf_read_firmware(elf, &fw)) { fprintf(stderr, "ocm_sim: cannot read %s\n", elf); return 2; }
  avr = avr_make_mcu_by_name(mcu);
  if (!avr) { fprintf(stderr, "ocm_sim: unknown --mcu %s\n", mcu); return 2; }
  avr_init(avr);
  fw.frequency = f_cpu;
  avr_load_firmware(avr, &fw);
  avr->frequency = f_cpu;
  avr->sleep = skip_sleep;
  avr->vcc = 5000;
  avr->avcc = 1023;  // see the header: the harness hands the ADC its code directly
  avr->aref = 1023;

  uint32_t flags = 0;  // no stdio echo, no polling sleep
  avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
  uart_in = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT);
  avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT), on_uart_out, NULL);
  avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XON), on_xon, NULL);
  avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XOFF), on_xoff, NULL);
  for (int i = 0; i < 8; i++) adc_in[i] = avr_io_getirq(avr, AVR_IOCTL_ADC_GETIRQ, ADC_IRQ_ADC0 + i);

  int slave;
  char name[256];
  struct termios tio;
  if (openpty(&pty_master, &slave, name, NULL, NULL)) { perror("ocm_sim: openpty"); return 2; }
  tcgetattr(slave, &tio);
  cfmakeraw(&tio);
  tcsetattr(slave, TCSANOW, &tio);  // the slave stays open: no EIO while no host is attached
  fcntl(pty_master, F_SETFL, O_NONBLOCK);
  fcntl(0, F_SETFL, O_NONBLOCK);
  if (link) {
    unlink(link);
    if (symlink(name, link)) { perror("ocm_sim: --link"); return 2; }
  }
  for (int i = 0; i < n_out; i++) out_mV[i] = -2.0;
  memset(out_regs, 0xFF, sizeof out_regs);
  check_outputs();
  fprintf(evt, "READY %s %u\n", name, f_cpu);

  const avr_cycle_count_t poll_cycles = f_cpu / 4000;  // host I/O every 250 us of AVR time
  const avr_cycle_count_t tick_cycles = (avr_cycle_count_t)(tick_us * 1e-6 * f_cpu);
  const avr_cycle_count_t out_cycles = f_cpu / 1000000 ? f_cpu / 1000000 : 1;
  avr_cycle_count_t next_poll = 0, next_tick = tick_cycles, next_out = 0;
  double t0 = wall_s();
  const char *reason = "quit";
  for (;;) {
    if (lockstep && (avr->cycle >= run_limit || bytes_read < run_bytes)) {
      // hold: report once at the limit, then wait for host bytes and the next RUN
      if (avr->cycle >= run_limit && !at_reported) {
        fprintf(evt, "AT %llu\n", (unsigned long long)avr->cycle);
        at_reported = 1;
      }
      struct pollfd fds[2] = {{pty_master, POLLIN, 0}, {0, POLLIN, 0}};
      if (poll(fds, 2, 1000) > 0) {
        if (fds[0].revents & POLLIN) read_pty();
        if (fds[1].revents & (POLLIN | POLLHUP) && read_stdin()) break;
      }
      continue;
    }
    int state = avr_run(avr);
    if (state == cpu_Done || state == cpu_Crashed) { reason = state == cpu_Done ? "done" : "crashed"; break; }
    if (avr->cycle >= next_out) {  // outputs sampled every microsecond of AVR time
      check_outputs();
      next_out = avr->cycle + out_cycles;
    }
    if (avr->cycle >= next_tick) {
      fprintf(evt, "T %llu\n", (unsigned long long)avr->cycle);
      next_tick += tick_cycles;
    }
    if (avr->cycle < next_poll) continue;
    next_poll = avr->cycle + poll_cycles;
    int wait_ms = 0;
    if (speed > 0 && !lockstep) {
      double ahead = avr->cycle / (double)f_cpu / speed - (wall_s() - t0);
      if (ahead > 0.002) wait_ms = (int)(ahead * 1000);
    }
    struct pollfd fds[2] = {{pty_master, POLLIN, 0}, {0, POLLIN, 0}};
    if (poll(fds, 2, wait_ms) > 0) {
      if (fds[0].revents & POLLIN) read_pty();
      if (fds[1].revents & (POLLIN | POLLHUP) && read_stdin()) break;
    }
  }
  fprintf(evt, "END %llu %s\n", (unsigned long long)avr->cycle, reason);
  if (link) unlink(link);
  return 0;
}

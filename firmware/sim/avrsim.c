/*
 * avrsim — runs a firmware ELF on simavr as an Arduino Uno (ATmega328P, 16 MHz) and lets
 * one Python process play the physical world around it, in lockstep on simulated time.
 *
 *   avrsim [options] firmware.elf
 *
 * The channel (binary frames, little-endian) is the process's stdin (commands) and the
 * stdout it was started with (events); everything simavr prints goes to stderr, so the
 * event stream stays clean and no fixed /tmp names are involved (parallel runs are fine).
 * Frame: kind u8, length u16, payload. Commands (Python -> harness):
 *   'R' u64 until          run the MCU until cycle `until`, then answer 'D'
 *   'U' u64 start, bytes   bytes for UART RX (D0, the A1's TX), on the line no earlier
 *                          than cycle `start`, back to back at the UART baud
 *   'S' bytes              bytes to bit-bang into D2 (SoftwareSerial RX, the HC-05's TX)
 *   'A' u8 ch, u16 mV      voltage on an ADC pin (A0 = battery divider)
 *   'W' u16 addr, bytes    write bytes into the EEPROM (a programmer would; kept across 'X')
 *   'X'                    reset the MCU (as the reset pin: RAM lost, EEPROM kept)
 *   'I'                    answer 'I' (memory report)
 *   'Q'                    quit
 * Events (harness -> Python), in cycle order within one run:
 *   'H' u32 hz, u8 version              once at start
 *   'T' u64 cycle, bytes                 UART TX bytes (D1, to the HC-05); cycle of the first
 *   'L' u64 cycle, bytes                 bytes decoded from D3 (SoftwareSerial TX, to the A1)
 *   'P' u64 rise, u32 width              one servo pulse on D9, width in cycles
 *   'M' u64 cycle, u16 d5, u16 d6        motor PWM duty (0..65535) when it changes
 *   'G' u64 cycle, u8 portb, u8 portd    levels of D4, D7, D8, D13 (and the rest) on change
 *   'D' u64 cycle, u32 rx_handed, u32 rx_overrun, u32 d3_framing_errors, u32 d2_sent
 *   'I' u16 lowest_sp, u16 n, n bytes, u16 m, m bytes   the lowest stack pointer since
 *                                        start, the EEPROM, the SRAM (from 0x100)
 *   'E' text                             fatal: the MCU stopped / crashed, or the watchdog
 *
 * Options: -s SPEED (0 = as fast as possible, 1 = real time, 2 = twice real time …),
 *          -w SECONDS wall-clock watchdog, re-armed by every command: the longest wait for a
 *             command and the longest run (default 60; 0 = none), -b UART_BAUD (115200),
 *          -B SOFT_BAUD (115200, D2/D3), -W PWM_WINDOW cycles (16384 = one Timer0 PWM period),
 *          -v / -vv simavr's log on stderr.
 * Exit: 0 on 'Q', stdin EOF or SIGTERM; 2 when the MCU stops; 3 on the watchdog.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <signal.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include <sim_avr.h>
#include <sim_elf.h>
#include <sim_io.h>
#include <sim_irq.h>
#include <sim_cycle_timers.h>
#include <avr_uart.h>
#include <avr_ioport.h>
#include <avr_adc.h>
#include <avr_timer.h>
#include <avr_eeprom.h>

#define CHANNEL_VERSION 1
#define F_CPU_HZ 16000000u

/* Pins (firmware/mirrorscan/src/board.h): port letter and bit of each Uno pin the world touches. */
#define PIN_SOFT_RX 2  /* PD2 <- HC-05 TXD (we bit-bang) */
#define PIN_SOFT_TX 3  /* PD3 -> A1 RX (we decode) */
#define PIN_MOTOCTL 4  /* PD4 */
#define PIN_PWM_L 5    /* PD5 (OC0B) */
#define PIN_PWM_R 6    /* PD6 (OC0A) */
#define PIN_DIR_L 7    /* PD7 */
#define PIN_DIR_R 0    /* PB0 = D8 */
#define PIN_SERVO 1    /* PB1 = D9 (OC1A) */
#define PIN_LED 5      /* PB5 = D13 */

/* A real ATmega328P holds 2 received bytes in its FIFO and a third in the shift register;
 * a start bit arriving while all three are unread loses a byte (DOR). */
#define UART_HW_DEPTH 3
#define RX_QUEUE 16384 /* bytes waiting for the line (power of two) */
#define TX_QUEUE 4096  /* bytes waiting for D2 (power of two) */

static avr_t *avr;
static int events_fd = 1;
static volatile sig_atomic_t stop_requested;
static int exit_code; /* 2 once the MCU has stopped or crashed */

static struct {
    double speed;
    unsigned watchdog_s;
    unsigned uart_baud, soft_baud;
    avr_cycle_count_t pwm_window;
} opt = {0.0, 60, 115200, 115200, 16384};

/* ------------------------------------------------------------------ event output */

static uint8_t *out_buf;
static size_t out_len, out_cap;

static void out_reserve(size_t n)
{
    if (out_len + n <= out_cap)
        return;
    while (out_len + n > out_cap)
        out_cap = out_cap ? out_cap * 2 : 65536;
    out_buf = realloc(out_buf, out_cap);
    if (!out_buf) {
        fprintf(stderr, "avrsim: out of memory\n");
        _exit(4);
    }
}

static void put_u8(uint8_t v) { out_reserve(1); out_buf[out_len++] = v; }
static void put_u16(uint16_t v) { put_u8(v & 0xFF); put_u8(v >> 8); }
static void put_u32(uint32_t v) { put_u16(v & 0xFFFF); put_u16(v >> 16); }
static void put_u64(uint64_t v) { put_u32((uint32_t)v); put_u32((uint32_t)(v >> 32)); }
static void put_bytes(const uint8_t *p, size_t n) { out_reserve(n); memcpy(out_buf + out_len, p, n); out_len += n; }
static void event_begin(char kind, size_t len) { put_u8((uint8_t)kind); put_u16((uint16_t)len); }

static void write_all(int fd, const uint8_t *p, size_t n)
{
    while (n) {
        ssize_t w = write(fd, p, n);
        if (w < 0) {
            if (errno == EINTR)
                continue;
            _exit(0); /* the reader went away: nothing left to do */
        }
        p += w;
        n -= (size_t)w;
    }
}

static void out_flush(void)
{
    write_all(events_fd, out_buf, out_len);
    out_len = 0;
}

static void event_text(char kind, const char *text)
{
    size_t n = strlen(text);
    event_begin(kind, n);
    put_bytes((const uint8_t *)text, n);
}

/* Byte streams are batched per run: one event per run and direction. */
struct byte_batch {
    char kind;
    uint64_t first_cycle;
    uint8_t data[1024];
    size_t n;
};
static struct byte_batch uart_tx = {.kind = 'T'}, soft_tx = {.kind = 'L'};

static void batch_flush(struct byte_batch *b)
{
    if (!b->n)
        return;
    event_begin(b->kind, 8 + b->n);
    put_u64(b->first_cycle);
    put_bytes(b->data, b->n);
    b->n = 0;
}

static void batch_add(struct byte_batch *b, uint8_t v)
{
    if (b->n == sizeof b->data)
        batch_flush(b);
    if (!b->n)
        b->first_cycle = avr->cycle;
    b->data[b->n++] = v;
}

/* ------------------------------------------------------------------ counters */

static struct {
    uint32_t rx_handed, rx_overrun, d3_framing, d2_sent;
    uint16_t lowest_sp;
} stats = {0, 0, 0, 0, 0xFFFF};

/* ------------------------------------------------------------------ UART RX: the A1's line */

static avr_uart_t *uart0;
static avr_irq_t *uart_in_irq;
static struct {
    uint8_t byte[RX_QUEUE];
    uint64_t start[RX_QUEUE];
    unsigned head, tail;
    double line_free; /* cycle at which the line can carry the next start bit */
} rxq;

static avr_cycle_count_t uart_rx_next(avr_t *a, avr_cycle_count_t when, void *param);

/* Bytes in simavr's RX FIFO the firmware has not read yet (the header declares the FIFO but
 * defines its accessors only inside simavr, so count the cursors here). */
static unsigned uart_unread(void)
{
    return (unsigned)(uart0->input.write + uart_fifo_fifo_size - uart0->input.read) & (uart_fifo_fifo_size - 1);
}

static double uart_frame_cycles(void) { return 10.0 * F_CPU_HZ / opt.uart_baud; }

static void uart_rx_schedule(void)
{
    if (rxq.head == rxq.tail || avr_cycle_timer_status(avr, uart_rx_next, NULL))
        return;
    double at = rxq.start[rxq.tail & (RX_QUEUE - 1)];
    if (at < rxq.line_free)
        at = rxq.line_free;
    avr_cycle_count_t delay = at > (double)avr->cycle ? (avr_cycle_count_t)(at - (double)avr->cycle) : 1;
    avr_cycle_timer_register(avr, delay ? delay : 1, uart_rx_next, NULL);
}

/* A start bit begins: simavr's RX pump makes the byte visible one frame later, so we hand it
 * over now; unless the real chip's buffer would be full, in which case it is lost. */
static avr_cycle_count_t uart_rx_next(avr_t *a, avr_cycle_count_t when, void *param)
{
    (void)param;
    unsigned i = rxq.tail++ & (RX_QUEUE - 1);
    double start = rxq.start[i] > rxq.line_free ? rxq.start[i] : rxq.line_free;
    if (start < (double)when)
        start = (double)when;
    rxq.line_free = start + uart_frame_cycles();
    int rx_enabled = a->data[uart0->rxen.reg] & (1 << uart0->rxen.bit);
    if (!rx_enabled) {
        /* the receiver is off (before the firmware's Serial setup): the byte passes unseen */
    } else if (uart_unread() < UART_HW_DEPTH) {
        avr_raise_irq(uart_in_irq, rxq.byte[i]);
        stats.rx_handed++;
    } else {
        stats.rx_overrun++;
    }
    if (rxq.head != rxq.tail) {
        double at = rxq.start[rxq.tail & (RX_QUEUE - 1)];
        if (at < rxq.line_free)
            at = rxq.line_free;
        avr_cycle_count_t next = (avr_cycle_count_t)at;
        return next > when ? next : when + 1;
    }
    return 0;
}

static void uart_rx_queue(uint64_t start, const uint8_t *p, size_t n)
{
    for (size_t k = 0; k < n; k++) {
        if (rxq.head - rxq.tail == RX_QUEUE) {
            /* the driver queued far more than the line carries: a bug on its side */
            fprintf(stderr, "avrsim: UART RX queue full (%d bytes), byte dropped\n", RX_QUEUE);
            continue;
        }
        unsigned i = rxq.head++ & (RX_QUEUE - 1);
        rxq.byte[i] = p[k];
        rxq.start[i] = (double)start;
    }
    uart_rx_schedule();
}

static void uart_tx_hook(avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq; (void)param;
    batch_add(&uart_tx, (uint8_t)value);
}

/* simavr counts a parity bit that 8N1 does not have (11 bit times a byte): after the firmware
 * sets the baud, fix the byte time to the real 10 bits so TX runs at the true line rate. */
static avr_io_write_t ubrr_write_orig;
static void *ubrr_write_param;
static void ubrr_write_hook(avr_t *a, avr_io_addr_t addr, uint8_t v, void *param)
{
    (void)param;
    ubrr_write_orig(a, addr, v, ubrr_write_param);
    uint32_t ubrr = avr_regbit_get(a, uart0->ubrrl) | (avr_regbit_get(a, uart0->ubrrh) << 8);
    uint32_t cycles_per_bit = (ubrr + 1) * 8 * (avr_regbit_get(a, uart0->u2x) ? 1 : 2);
    uart0->cycles_per_byte = cycles_per_bit * 10;
}

/* ------------------------------------------------------------------ Timer1 OCR writes */

/* simavr 1.6 ignores an OCR1x write in PWM modes with ICR1 as TOP (mode 14, the servo's):
 * the compare time is only recomputed when TCCR1x change, so the D9 pulse would never follow
 * the firmware. Newer simavr fixes this; here we recompute it after each write. The compare
 * timer for the running period is already scheduled, so the new width starts at the next
 * BOTTOM — the datasheet's double buffering. */
static avr_timer_t *timer1;
static struct { avr_io_write_t orig; void *param; } ocr_write[2];

static void ocr_write_hook(avr_t *a, avr_io_addr_t addr, uint8_t v, void *param)
{
    int k = (int)(intptr_t)param;
    ocr_write[k].orig(a, addr, v, ocr_write[k].param);
    avr_timer_comp_t *comp = &timer1->comp[k];
    int pwm = timer1->mode.kind == avr_timer_wgm_pwm || timer1->mode.kind == avr_timer_wgm_fast_pwm;
    if (!pwm || timer1->mode.top != avr_timer_wgm_reg_icr || !timer1->cs_div_value)
        return;
    uint32_t ocr = a->data[comp->r_ocr] | (a->data[comp->r_ocrh] << 8);
    comp->comp_cycles = ocr <= timer1->tov_top ? (uint64_t)ocr * timer1->cs_div_value : 0;
}

static avr_timer_t *find_timer(char name);

static void hook_timer1_ocr(void)
{
    timer1 = find_timer('1');
    if (!timer1)
        return;
    for (int k = 0; k < 2; k++) {
        int i = AVR_DATA_TO_IO(timer1->comp[k].r_ocr);
        ocr_write[k].orig = avr->io[i].w.c;
        ocr_write[k].param = avr->io[i].w.param;
        if (ocr_write[k].orig) {
            avr->io[i].w.c = ocr_write_hook;
            avr->io[i].w.param = (void *)(intptr_t)k;
        }
    }
}

/* ------------------------------------------------------------------ D2: bit-banged downlink */

static avr_irq_t *portd_irq, *portb_irq;
static struct {
    uint8_t byte[TX_QUEUE];
    unsigned head, tail;
    double frame_start; /* cycle of the current byte's start bit */
    int bit;            /* 0 = start bit … 9 = stop bit; -1 = idle */
    uint8_t cur;
} d2 = {.bit = -1};

static double soft_bit_cycles(void) { return (double)F_CPU_HZ / opt.soft_baud; }

/* Drive D2 like the HC-05's TX does. simavr re-raises an input pin from its PORT bit (the
 * pull-up SoftwareSerial turns on) when the firmware configures the port, which would pull
 * a start bit up mid-byte; declaring the level as the pin's external drive makes simavr
 * repeat it instead, as the stronger driver wins on a real pin. */
static void d2_drive(int level)
{
    avr_ioport_external_t ext = {.name = 'D', .mask = 1 << PIN_SOFT_RX, .value = (unsigned)level << PIN_SOFT_RX};
    avr_ioctl(avr, AVR_IOCTL_IOPORT_SET_EXTERNAL('D'), &ext);
    avr_raise_irq(portd_irq + PIN_SOFT_RX, level);
}

static avr_cycle_count_t d2_edge(avr_t *a, avr_cycle_count_t when, void *param)
{
    (void)a; (void)param;
    if (d2.bit < 0) {
        if (d2.head == d2.tail)
            return 0;
        d2.cur = d2.byte[d2.tail++ & (TX_QUEUE - 1)];
        d2.frame_start = (double)when;
        d2.bit = 0;
    }
    int level = d2.bit == 0 ? 0 : d2.bit == 9 ? 1 : (d2.cur >> (d2.bit - 1)) & 1;
    d2_drive(level);
    d2.bit++;
    if (d2.bit == 10) { /* stop bit is on the line; the next start bit follows it */
        d2.bit = -1;
        stats.d2_sent++;
        if (d2.head == d2.tail)
            return 0; /* the timer re-arms when more bytes come */
        /* next start: one stop bit after this edge */
        double next = d2.frame_start + 10 * soft_bit_cycles();
        return next > (double)when ? (avr_cycle_count_t)next : when + 1;
    }
    double next = d2.frame_start + d2.bit * soft_bit_cycles();
    return next > (double)when ? (avr_cycle_count_t)next : when + 1;
}

static void d2_queue(const uint8_t *p, size_t n)
{
    for (size_t k = 0; k < n; k++) {
        if (d2.head - d2.tail == TX_QUEUE)
            break;
        d2.byte[d2.head++ & (TX_QUEUE - 1)] = p[k];
    }
    if (d2.bit < 0 && !avr_cycle_timer_status(avr, d2_edge, NULL))
        avr_cycle_timer_register(avr, 1, d2_edge, NULL);
}

/* ------------------------------------------------------------------ D3: decode the MCU's requests */

static struct {
    int level;     /* last level seen on the pin */
    int bit;       /* -1 idle, 0..7 data, 8 stop */
    uint8_t value;
    double start;  /* cycle of the start edge */
} d3 = {1, -1, 0, 0};

static avr_cycle_count_t d3_sample(avr_t *a, avr_cycle_count_t when, void *param)
{
    (void)a; (void)param; (void)when;
    if (d3.bit < 8) {
        d3.value |= (uint8_t)(d3.level << d3.bit);
        d3.bit++;
        return (avr_cycle_count_t)(d3.start + (1.5 + d3.bit) * soft_bit_cycles());
    }
    if (d3.level)
        batch_add(&soft_tx, d3.value);
    else
        stats.d3_framing++;
    d3.bit = -1;
    return 0;
}

static void d3_hook(avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq; (void)param;
    int level = value & 1;
    if (level == d3.level)
        return;
    d3.level = level;
    if (!level && d3.bit < 0) { /* falling edge on an idle line: a start bit */
        d3.bit = 0;
        d3.value = 0;
        d3.start = (double)avr->cycle;
        avr_cycle_timer_register(avr, (avr_cycle_count_t)(1.5 * soft_bit_cycles()), d3_sample, NULL);
    }
}

/* ------------------------------------------------------------------ D9: servo pulses */

static uint64_t servo_rise;
static int servo_level;

static void servo_level_changed(int level)
{
    if (level == servo_level)
        return;
    servo_level = level;
    if (level) {
        servo_rise = avr->cycle;
    } else if (servo_rise) {
        event_begin('P', 12);
        put_u64(servo_rise);
        put_u32((uint32_t)(avr->cycle - servo_rise));
    }
}

/* ------------------------------------------------------------------ D5/D6: motor PWM duty */

struct pwm_meter {
    int level;
    uint64_t since;     /* cycle of the last edge or window start */
    uint64_t high;      /* high cycles in this window */
    uint16_t reported;
};
static struct pwm_meter pwm[2];

static void pwm_edge(struct pwm_meter *m, int level)
{
    if (level == m->level)
        return;
    if (m->level)
        m->high += avr->cycle - m->since;
    m->since = avr->cycle;
    m->level = level;
}

static void pwm_l_changed(int level) { pwm_edge(&pwm[0], level); }
static void pwm_r_changed(int level) { pwm_edge(&pwm[1], level); }

/* Every window (one PWM period, so the phase does not matter) the duty is high/window. */
static void oc_update_all(void);

static avr_cycle_count_t pwm_window(avr_t *a, avr_cycle_count_t when, void *param)
{
    (void)param;
    oc_update_all();
    uint16_t duty[2];
    int changed = 0;
    for (int k = 0; k < 2; k++) {
        struct pwm_meter *m = &pwm[k];
        if (m->level)
            m->high += a->cycle - m->since;
        m->since = a->cycle;
        uint64_t d = m->high * 65535u / opt.pwm_window;
        duty[k] = d > 65535 ? 65535 : (uint16_t)d;
        m->high = 0;
        /* ignore jitter below 1/512 of full scale (instruction granularity at the edges) */
        if (abs((int)duty[k] - (int)m->reported) > 128 || ((duty[k] == 0 || duty[k] == 65535) && duty[k] != m->reported))
            changed = 1;
    }
    if (changed) {
        pwm[0].reported = duty[0];
        pwm[1].reported = duty[1];
        event_begin('M', 12);
        put_u64(a->cycle);
        put_u16(duty[0]);
        put_u16(duty[1]);
    }
    return when + opt.pwm_window;
}

/* ------------------------------------------------------------------ output-compare pins */

/* D5, D6 and D9 are driven by a timer's compare output while its COM bits connect it, and by
 * PORT otherwise (analogWrite 0/255 is a plain digitalWrite). simavr 1.6 re-raises every
 * output pin from PORT on any write to the port — a digitalWrite(8) or the SoftwareSerial TX
 * on D3 would cut a running pulse short, which the real override logic never does. So each
 * of these pins is measured from the timer's compare output while COM is set, from the pin
 * otherwise. */
struct oc_pin {
    avr_timer_t *timer;
    int comp;
    avr_io_addr_t r_port; /* PORTx, for the level while the timer is disconnected */
    int bit;
    int timer_level, level;
    void (*changed)(int level);
};
static struct oc_pin oc_servo = {.comp = 0, .changed = servo_level_changed};
static struct oc_pin oc_pwm_l = {.comp = 1, .changed = pwm_l_changed};   /* OC0B */
static struct oc_pin oc_pwm_r = {.comp = 0, .changed = pwm_r_changed};   /* OC0A */

static void oc_update(struct oc_pin *o)
{
    int connected = o->timer && avr_regbit_get(avr, o->timer->comp[o->comp].com) != 0;
    int level = connected ? o->timer_level : (avr->data[o->r_port] >> o->bit) & 1;
    if (level != o->level) {
        o->level = level;
        o->changed(level);
    }
}

static void oc_timer_hook(avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    struct oc_pin *o = param;
    o->timer_level = value & 1;
    oc_update(o);
}

static void oc_port_hook(avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq; (void)value;
    oc_update((struct oc_pin *)param);
}

/* A COM write raises no IRQ: the PWM window re-evaluates the pins every millisecond too. */
static void oc_update_all(void);

static avr_timer_t *find_timer(char name)
{
    for (avr_io_t *io = avr->io_port; io; io = io->next)
        if (!strcmp(io->kind, "timer") && ((avr_timer_t *)io)->name == name)
            return (avr_timer_t *)io;
    return NULL;
}

static void connect_oc_pin(struct oc_pin *o, char timer, char port_name, avr_irq_t *port, int bit)
{
    for (avr_io_t *io = avr->io_port; io; io = io->next)
        if (!strcmp(io->kind, "port") && ((avr_ioport_t *)io)->name == port_name)
            o->r_port = ((avr_ioport_t *)io)->r_port;
    if (!o->r_port) {
        fprintf(stderr, "avrsim: no port %c\n", port_name);
        exit(1);
    }
    o->bit = bit;
    o->timer = find_timer(timer);
    if (o->timer)
        avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_TIMER_GETIRQ(timer), TIMER_IRQ_OUT_COMP + o->comp),
                                oc_timer_hook, o);
    avr_irq_register_notify(port + bit, oc_port_hook, o);
}

static void oc_update_all(void)
{
    oc_update(&oc_servo);
    oc_update(&oc_pwm_l);
    oc_update(&oc_pwm_r);
}

/* ------------------------------------------------------------------ other pins */

static uint8_t level_b, level_d;
#define WATCHED_B ((1 << PIN_DIR_R) | (1 << PIN_LED))
#define WATCHED_D ((1 << PIN_MOTOCTL) | (1 << PIN_DIR_L))

static void gpio_report(void)
{
    event_begin('G', 10);
    put_u64(avr->cycle);
    put_u8(level_b);
    put_u8(level_d);
}

static void gpio_hook(avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    intptr_t id = (intptr_t)param; /* 'B' << 8 | bit, 'D' << 8 | bit */
    uint8_t *lv = (id >> 8) == 'B' ? &level_b : &level_d;
    uint8_t mask = (uint8_t)(1 << (id & 7));
    uint8_t old = *lv;
    *lv = (value & 1) ? (old | mask) : (old & ~mask);
    if (*lv != old)
        gpio_report();
}

/* ------------------------------------------------------------------ command input */

static uint8_t in_buf[1 << 17];
static size_t in_len;

static int read_more(void)
{
    for (;;) {
        ssize_t r = read(0, in_buf + in_len, sizeof in_buf - in_len);
        if (r > 0) {
            in_len += (size_t)r;
            return 1;
        }
        if (r == 0)
            return 0;
        if (errno != EINTR || stop_requested)
            return 0;
    }
}

static uint64_t get_u64(const uint8_t *p)
{
    uint64_t v = 0;
    for (int k = 7; k >= 0; k--)
        v = (v << 8) | p[k];
    return v;
}

/* ------------------------------------------------------------------ running */

static struct timespec wall0;
static uint64_t cycle0;

static void throttle(void)
{
    if (opt.speed <= 0)
        return;
    struct timespec now;
    clock_gettime(CLOCK_MONOTONIC, &now);
    double wall = (now.tv_sec - wall0.tv_sec) + (now.tv_nsec - wall0.tv_nsec) * 1e-9;
    double sim = (double)(avr->cycle - cycle0) / F_CPU_HZ / opt.speed;
    if (sim > wall + 0.0005) {
        double d = sim - wall;
        struct timespec ts = {(time_t)d, (long)((d - (time_t)d) * 1e9)};
        nanosleep(&ts, NULL);
    }
}

static void fatal_event(const char *text)
{
    batch_flush(&uart_tx);
    batch_flush(&soft_tx);
    event_text('E', text);
    out_flush();
}

static int run_until(uint64_t until)
{
    uint64_t next_throttle = avr->cycle + F_CPU_HZ / 1000;
    while (avr->cycle < until && !stop_requested) {
        int state = avr_run(avr);
        uint16_t sp = (uint16_t)(avr->data[R_SPL] | (avr->data[R_SPH] << 8));
        if (sp < stats.lowest_sp && sp >= 0x100)   /* 0 before the startup code sets it */
            stats.lowest_sp = sp;
        if (state == cpu_Done || state == cpu_Crashed) {
            char msg[96];
            snprintf(msg, sizeof msg, "MCU %s at cycle %llu (pc 0x%04x)",
                     state == cpu_Done ? "stopped (sleep with interrupts off)" : "crashed",
                     (unsigned long long)avr->cycle, avr->pc);
            fatal_event(msg);
            exit_code = 2;
            return 0;
        }
        if (avr->cycle >= next_throttle) {
            throttle();
            next_throttle = avr->cycle + F_CPU_HZ / 1000;
        }
    }
    batch_flush(&uart_tx);
    batch_flush(&soft_tx);
    event_begin('D', 24);
    put_u64(avr->cycle);
    put_u32(stats.rx_handed);
    put_u32(stats.rx_overrun);
    put_u32(stats.d3_framing);
    put_u32(stats.d2_sent);
    out_flush();
    return 1;
}

/* Handle whole commands in the input buffer; returns 0 to quit. */
static int serve(void)
{
    for (;;) {
        while (in_len < 3 || in_len < 3u + (in_buf[1] | (in_buf[2] << 8))) {
            if (in_len == sizeof in_buf) {
                fprintf(stderr, "avrsim: command too long\n");
                return 0;
            }
            if (!read_more())
                return 0;
        }
        if (opt.watchdog_s)
            alarm(opt.watchdog_s); /* a driver that is alive gets a fresh allowance */
        char kind = (char)in_buf[0];
        size_t len = in_buf[1] | (in_buf[2] << 8);
        const uint8_t *p = in_buf + 3;
        switch (kind) {
        case 'R':
            if (len != 8 || !run_until(get_u64(p)) || stop_requested)
                return 0;
            break;
        case 'U':
            if (len >= 8)
                uart_rx_queue(get_u64(p), p + 8, len - 8);
            break;
        case 'S':
            d2_queue(p, len);
            break;
        case 'A':
            if (len == 3) {
                avr_irq_t *adc = avr_io_getirq(avr, AVR_IOCTL_ADC_GETIRQ, p[0] & 7);
                if (adc)
                    avr_raise_irq(adc, p[1] | (p[2] << 8));
            }
            break;
        case 'W':
            if (len >= 2) {
                uint16_t addr = (uint16_t)(p[0] | (p[1] << 8));
                avr_eeprom_desc_t d = {(uint8_t *)p + 2, addr, (uint32_t)(len - 2)};
                avr_ioctl(avr, AVR_IOCTL_EEPROM_SET, &d);
            }
            break;
        case 'X':
            avr_reset(avr);
            break;
        case 'I': {
            uint8_t ee[1024];
            avr_eeprom_desc_t d = {NULL, 0, sizeof ee};
            avr_ioctl(avr, AVR_IOCTL_EEPROM_GET, &d);
            memcpy(ee, d.ee, sizeof ee);
            event_begin('I', 6 + sizeof ee + 2048);
            put_u16(stats.lowest_sp);
            put_u16(sizeof ee);
            for (size_t k = 0; k < sizeof ee; k++)
                put_u8(ee[k]);
            put_u16(2048);
            for (size_t k = 0; k < 2048; k++)
                put_u8(avr->data[0x100 + k]);
            out_flush();
            break;
        }
        case 'Q':
            return 0;
        default:
            fprintf(stderr, "avrsim: unknown command 0x%02x\n", (unsigned)in_buf[0]);
            return 0;
        }
        memmove(in_buf, in_buf + 3 + len, in_len - 3 - len);
        in_len -= 3 + len;
    }
}

static void on_sigterm(int sig) { (void)sig; stop_requested = 1; }

static void on_alarm(int sig)
{
    (void)sig;
    static const char msg[] = "wall-clock watchdog expired";
    uint8_t hdr[3] = {'E', sizeof msg - 1, 0};
    /* only async-signal-safe calls here; a half-written event before it cannot be helped */
    if (write(events_fd, hdr, 3) < 0 || write(events_fd, msg, sizeof msg - 1) < 0)
        _exit(3);
    _exit(3);
}

static void usage(void)
{
    fprintf(stderr, "usage: avrsim [-s speed] [-w watchdog_s] [-b uart_baud] [-B soft_baud] [-W pwm_window] [-v] firmware.elf\n");
    exit(1);
}

static void connect_pin(avr_irq_t *port, int bit, avr_irq_notify_t fn, intptr_t param)
{
    avr_irq_register_notify(port + bit, fn, (void *)param);
}

int main(int argc, char **argv)
{
    int c;
    int verbose = 0;
    while ((c = getopt(argc, argv, "s:w:b:B:W:v")) != -1) {
        switch (c) {
        case 's': opt.speed = atof(optarg); break;
        case 'w': opt.watchdog_s = (unsigned)atoi(optarg); break;
        case 'b': opt.uart_baud = (unsigned)atoi(optarg); break;
        case 'B': opt.soft_baud = (unsigned)atoi(optarg); break;
        case 'W': opt.pwm_window = (avr_cycle_count_t)atoll(optarg); break;
        case 'v': verbose++; break;
        default: usage();
        }
    }
    if (optind != argc - 1 || !opt.uart_baud || !opt.soft_baud || !opt.pwm_window)
        usage();

    /* Events go to the stdout we were given; simavr's own chatter goes to stderr. */
    events_fd = dup(1);
    dup2(2, 1);

    /* no SA_RESTART: a signal must interrupt the blocking read of the next command */
    struct sigaction sa;
    memset(&sa, 0, sizeof sa);
    sa.sa_handler = on_sigterm;
    sigaction(SIGTERM, &sa, NULL);
    sigaction(SIGINT, &sa, NULL);
    signal(SIGPIPE, SIG_IGN);
    signal(SIGALRM, on_alarm);
    if (opt.watchdog_s)
        alarm(opt.watchdog_s);

    elf_firmware_t fw;
    memset(&fw, 0, sizeof fw);
    if (elf_read_firmware(argv[optind], &fw) != 0) {
        fprintf(stderr, "avrsim: cannot read firmware %s\n", argv[optind]);
        return 1;
    }
    avr = avr_make_mcu_by_name("atmega328p");
    if (!avr) {
        fprintf(stderr, "avrsim: simavr has no atmega328p\n");
        return 1;
    }
    avr_init(avr);
    avr->log = verbose > 1 ? LOG_TRACE : verbose ? LOG_DEBUG : LOG_WARNING;
    avr_load_firmware(avr, &fw);
    avr->frequency = F_CPU_HZ; /* the ELF carries no .mmcu section */
    avr->vcc = avr->avcc = avr->aref = 5000;

    /* UART0: no console echo, no usleep when the firmware polls. */
    uint32_t flags = 0;
    avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
    for (avr_io_t *io = avr->io_port; io; io = io->next)
        if (!strcmp(io->kind, "uart") && ((avr_uart_t *)io)->name == '0')
            uart0 = (avr_uart_t *)io;
    if (!uart0) {
        fprintf(stderr, "avrsim: no UART0\n");
        return 1;
    }
    uart_in_irq = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT), uart_tx_hook, NULL);
    int ubrr_io = AVR_DATA_TO_IO(uart0->ubrrl.reg);
    ubrr_write_orig = avr->io[ubrr_io].w.c;
    ubrr_write_param = avr->io[ubrr_io].w.param;
    avr->io[ubrr_io].w.c = ubrr_write_hook;
    hook_timer1_ocr();

    portb_irq = avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('B'), 0);
    portd_irq = avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('D'), 0);
    connect_pin(portd_irq, PIN_SOFT_TX, d3_hook, 0);
    connect_oc_pin(&oc_servo, '1', 'B', portb_irq, PIN_SERVO);
    connect_oc_pin(&oc_pwm_l, '0', 'D', portd_irq, PIN_PWM_L);
    connect_oc_pin(&oc_pwm_r, '0', 'D', portd_irq, PIN_PWM_R);
    connect_pin(portd_irq, PIN_MOTOCTL, gpio_hook, ('D' << 8) | PIN_MOTOCTL);
    connect_pin(portd_irq, PIN_DIR_L, gpio_hook, ('D' << 8) | PIN_DIR_L);
    connect_pin(portb_irq, PIN_DIR_R, gpio_hook, ('B' << 8) | PIN_DIR_R);
    connect_pin(portb_irq, PIN_LED, gpio_hook, ('B' << 8) | PIN_LED);
    d2_drive(1); /* the HC-05's TX idles high */
    avr_cycle_timer_register(avr, opt.pwm_window, pwm_window, NULL);

    clock_gettime(CLOCK_MONOTONIC, &wall0);
    cycle0 = avr->cycle;
    event_begin('H', 5);
    put_u32(F_CPU_HZ);
    put_u8(CHANNEL_VERSION);
    out_flush();

    serve();
    return exit_code;
}

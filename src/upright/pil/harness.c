/* upright's processor-in-the-loop harness: an AVR firmware (ELF) on simavr, cycle-accurate,
 * with what the robot puts around it, driven from Python (ctypes) one slice of cycles at a
 * time:
 *   - an MPU-6050 on the TWI bus (7-bit address given): its register file, written by the
 *     firmware (each write logged), read with the part's auto-incrementing pointer; its
 *     sample registers (0x3B-0x48) set by the host from the simulated robot; it can stop
 *     answering (no ACK: a part gone from the bus);
 *   - input pins the host drives (the encoders' channels), the analog inputs (the battery);
 *   - the UART's bytes out (the telemetry) kept for the host, bytes in (commands) fed;
 *   - writes to GPIOR0 stamped with the cycle count (the firmware's own markers, compiled in
 *     for the PIL build only);
 *   - the stack painted before the first instruction, so the deepest the stack went is read
 *     at the end.
 * Compiled by upright with the system's gcc against libsimavr (Debian's libsimavr-dev). */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <fcntl.h>
#include <unistd.h>

#include <simavr/avr_adc.h>
#include <simavr/avr_ioport.h>
#include <simavr/avr_twi.h>
#include <simavr/avr_uart.h>
#include <simavr/sim_avr.h>
#include <simavr/sim_elf.h>

#define UART_SIZE (1 << 20)
#define MARKS 65536
#define WRITES 256
#define PAINT 0xA5
#define READS 16384

typedef struct {
    avr_t *avr;
    avr_irq_t *irq;            /* the part's two TWI irqs */
    uint8_t address;           /* 8-bit: 7-bit address << 1 */
    uint8_t regs[128];
    int selected, index;
    uint8_t pointer;
    int absent;                /* 1: the part answers nothing; 2: it answers its address, then
                                  holds the bus (no byte comes back: a wedged part) */
    uint16_t writes[WRITES];   /* (register << 8) | value, in order */
    int nwrites;
    uint8_t *uart;
    size_t nuart;
    uint8_t mark_value[MARKS];
    uint64_t mark_cycle[MARKS];
    int nmarks;
    uint8_t latched[14];       /* the sample block as it was when the burst read began */
    uint64_t read_cycle[READS];  /* each burst read of the sample block: when, and what */
    uint8_t read_data[READS][14];
    int nreads;
    uint8_t drive_mask[16], drive_value[16];  /* the host's drive of each port's inputs */
    uint16_t paint_from, paint_to;
    int state;
} pil_t;

static void twi_hook(struct avr_irq_t *irq, uint32_t value, void *param) {
    pil_t *p = (pil_t *)param;
    avr_twi_msg_irq_t v;
    (void)irq;
    v.u.v = value;
    if (v.u.twi.msg & TWI_COND_STOP) {
        p->selected = 0;
        p->index = 0;
    }
    if (v.u.twi.msg & TWI_COND_START) {
        p->selected = 0;
        p->index = 0;
        if (p->absent != 1 && (v.u.twi.addr & 0xFE) == p->address) {
            p->selected = v.u.twi.addr;
            if ((v.u.twi.addr & 1) && p->pointer == 0x3B) {
                /* a burst read of the sample registers: the part serves one sampling
                   instant, whatever refreshes during the read (the datasheet's burst) */
                memcpy(p->latched, p->regs + 0x3B, 14);
                if (p->nreads < READS) {
                    p->read_cycle[p->nreads] = p->avr->cycle;
                    memcpy(p->read_data[p->nreads], p->latched, 14);
                    p->nreads++;
                }
            }
            avr_raise_irq(p->irq + TWI_IRQ_INPUT, avr_twi_irq_msg(TWI_COND_ACK, p->selected, 1));
        }
    }
    if (!p->selected) return;
    if (v.u.twi.msg & TWI_COND_WRITE) {
        avr_raise_irq(p->irq + TWI_IRQ_INPUT, avr_twi_irq_msg(TWI_COND_ACK, p->selected, 1));
        if (p->index == 0) {
            p->pointer = v.u.twi.data & 0x7F;
        } else {
            uint8_t reg = p->pointer;
            if (p->nwrites < WRITES) p->writes[p->nwrites++] = (uint16_t)(reg << 8 | v.u.twi.data);
            p->regs[reg] = v.u.twi.data;
            if (reg == 0x6B && (v.u.twi.data & 0x80)) {  /* DEVICE_RESET: back to power-on */
                uint8_t keep[14];
                memcpy(keep, p->regs + 0x3B, 14);
                memset(p->regs, 0, sizeof p->regs);
                memcpy(p->regs + 0x3B, keep, 14);
                p->regs[0x6B] = 0x40;  /* asleep */
                p->regs[0x75] = 0x68;  /* WHO_AM_I */
            }
            p->pointer = (uint8_t)((p->pointer + 1) & 0x7F);
        }
        p->index++;
    }
    if ((v.u.twi.msg & TWI_COND_READ) && p->absent == 2) return;  /* wedged: nothing back */
    if (v.u.twi.msg & TWI_COND_READ) {
        uint8_t data = p->pointer >= 0x3B && p->pointer < 0x3B + 14
                       ? p->latched[p->pointer - 0x3B] : p->regs[p->pointer];
        avr_raise_irq(p->irq + TWI_IRQ_INPUT, avr_twi_irq_msg(TWI_COND_READ, p->selected, data));
        p->pointer = (uint8_t)((p->pointer + 1) & 0x7F);
        p->index++;
    }
}

static void uart_hook(struct avr_irq_t *irq, uint32_t value, void *param) {
    pil_t *p = (pil_t *)param;
    (void)irq;
    if (p->nuart < UART_SIZE) p->uart[p->nuart++] = (uint8_t)value;
}

static void mark_hook(struct avr_t *avr, avr_io_addr_t addr, uint8_t v, void *param) {
    pil_t *p = (pil_t *)param;
    avr->data[addr] = v;
    if (p->nmarks < MARKS) {
        p->mark_value[p->nmarks] = v;
        p->mark_cycle[p->nmarks] = avr->cycle;
        p->nmarks++;
    }
}

static const char *twi_names[2] = {"8>mpu6050.out", "32<mpu6050.in"};

pil_t *pil_open(const char *elf, const char *mcu, uint32_t frequency, int imu_address,
                int paint_from) {
    elf_firmware_t firmware;
    pil_t *p = calloc(1, sizeof(pil_t));
    uint32_t flags = 0;
    if (!p) return NULL;
    int quiet = open("/dev/null", O_WRONLY), saved = dup(STDOUT_FILENO);
    int failed;
    memset(&firmware, 0, sizeof firmware);
    fflush(stdout);  /* simavr's ELF loader prints what it loaded: not on the host's stdout */
    if (quiet >= 0 && saved >= 0) dup2(quiet, STDOUT_FILENO);
    failed = elf_read_firmware(elf, &firmware) != 0;
    fflush(stdout);
    if (quiet >= 0 && saved >= 0) dup2(saved, STDOUT_FILENO);
    if (quiet >= 0) close(quiet);
    if (saved >= 0) close(saved);
    if (failed) { free(p); return NULL; }
    p->avr = avr_make_mcu_by_name(mcu);
    if (!p->avr) { free(p); return NULL; }
    avr_init(p->avr);
    p->avr->frequency = frequency;
    p->avr->log = 0;
    fflush(stdout);
    saved = dup(STDOUT_FILENO);
    quiet = open("/dev/null", O_WRONLY);
    if (quiet >= 0 && saved >= 0) dup2(quiet, STDOUT_FILENO);
    avr_load_firmware(p->avr, &firmware);
    fflush(stdout);
    if (quiet >= 0 && saved >= 0) dup2(saved, STDOUT_FILENO);
    if (quiet >= 0) close(quiet);
    if (saved >= 0) close(saved);
    p->avr->frequency = frequency;  /* the ELF has no .mmcu section: ours */
    p->avr->vcc = p->avr->avcc = p->avr->aref = 5000;
    p->uart = malloc(UART_SIZE);
    p->address = (uint8_t)(imu_address << 1);
    p->regs[0x6B] = 0x40;
    p->regs[0x75] = 0x68;
    p->irq = avr_alloc_irq(&p->avr->irq_pool, 0, 2, twi_names);
    avr_irq_register_notify(p->irq + TWI_IRQ_OUTPUT, twi_hook, p);
    avr_connect_irq(p->irq + TWI_IRQ_INPUT, avr_io_getirq(p->avr, AVR_IOCTL_TWI_GETIRQ(0),
                                                          TWI_IRQ_INPUT));
    avr_connect_irq(avr_io_getirq(p->avr, AVR_IOCTL_TWI_GETIRQ(0), TWI_IRQ_OUTPUT),
                    p->irq + TWI_IRQ_OUTPUT);
    avr_ioctl(p->avr, AVR_IOCTL_UART_GET_FLAGS('0'), &flags);
    flags &= ~AVR_UART_FLAG_STDIO;  /* the bytes are the host's, not printed */
    avr_ioctl(p->avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
    avr_irq_register_notify(avr_io_getirq(p->avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT),
                            uart_hook, p);
    avr_register_io_write(p->avr, 0x3E, mark_hook, p);  /* GPIOR0 */
    p->paint_from = (uint16_t)paint_from;
    p->paint_to = (uint16_t)p->avr->ramend;
    if (paint_from > 0 && paint_from < (int)p->avr->ramend)
        memset(p->avr->data + paint_from, PAINT, p->avr->ramend - paint_from + 1);
    p->state = cpu_Running;
    return p;
}

/* run until the cycle count reaches `until`; the CPU's state (cpu_Running while it runs) */
int pil_run(pil_t *p, uint64_t until) {
    while (p->avr->cycle < until) {
        p->state = avr_run(p->avr);
        if (p->state == cpu_Done || p->state == cpu_Crashed) break;
    }
    return p->state;
}

uint64_t pil_cycle(pil_t *p) { return p->avr->cycle; }

void pil_set_regs(pil_t *p, int start, const uint8_t *bytes, int n) {
    int i;
    for (i = 0; i < n && start + i < 128; ++i) p->regs[start + i] = bytes[i];
}

int pil_reg(pil_t *p, int reg) { return p->regs[reg & 0x7F]; }

int pil_writes(pil_t *p, uint16_t *out, int max) {
    int n = p->nwrites < max ? p->nwrites : max;
    memcpy(out, p->writes, (size_t)n * sizeof(uint16_t));
    return n;
}

void pil_absent(pil_t *p, int absent) { p->absent = absent; }

/* drive an input pin from outside (an encoder's channel): an external drive that the
   firmware's pull-up (PORT written with the pin an input) does not override, as a driven
   line beats a weak pull-up; then the pin's edge, which its interrupt sees */
void pil_pin(pil_t *p, char port, int bit, int level) {
    avr_ioport_external_t external;
    int i = (port - 'A') & 15;
    p->drive_mask[i] |= (uint8_t)(1 << bit);
    if (level) p->drive_value[i] |= (uint8_t)(1 << bit);
    else p->drive_value[i] &= (uint8_t)~(1 << bit);
    external.name = (unsigned long)port;
    external.mask = p->drive_mask[i];
    external.value = p->drive_value[i];
    avr_ioctl(p->avr, AVR_IOCTL_IOPORT_SET_EXTERNAL(port), &external);
    avr_raise_irq(avr_io_getirq(p->avr, AVR_IOCTL_IOPORT_GETIRQ(port), bit), level ? 1 : 0);
}

void pil_adc(pil_t *p, int channel, int millivolts) {
    avr_raise_irq(avr_io_getirq(p->avr, AVR_IOCTL_ADC_GETIRQ, ADC_IRQ_ADC0 + channel),
                  (uint32_t)millivolts);
}

void pil_uart_in(pil_t *p, uint8_t byte) {
    avr_raise_irq(avr_io_getirq(p->avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT), byte);
}

int pil_data(pil_t *p, int address) { return p->avr->data[address]; }

/* a pin's level as the port drives it (an output's PORT bit) */
int pil_level(pil_t *p, char port, int bit) {
    avr_irq_t *irq = avr_io_getirq(p->avr, AVR_IOCTL_IOPORT_GETIRQ(port), bit);
    return irq ? (int)irq->value : -1;
}

size_t pil_uart(pil_t *p, uint8_t *out, size_t max) {
    size_t n = p->nuart < max ? p->nuart : max;
    memcpy(out, p->uart, n);
    memmove(p->uart, p->uart + n, p->nuart - n);
    p->nuart -= n;
    return n;
}

int pil_marks(pil_t *p, uint8_t *values, uint64_t *cycles, int max) {
    int n = p->nmarks < max ? p->nmarks : max;
    memcpy(values, p->mark_value, (size_t)n);
    memcpy(cycles, p->mark_cycle, (size_t)n * sizeof(uint64_t));
    memmove(p->mark_value, p->mark_value + n, (size_t)(p->nmarks - n));
    memmove(p->mark_cycle, p->mark_cycle + n, (size_t)(p->nmarks - n) * sizeof(uint64_t));
    p->nmarks -= n;
    return n;
}

/* the lowest address the stack reached (the first unpainted byte above paint_from), or -1 */
/* the burst reads of the sample block since the last call: cycles and 14 bytes each */
int pil_reads(pil_t *p, uint64_t *cycles, uint8_t *data, int max) {
    int n = p->nreads < max ? p->nreads : max;
    memcpy(cycles, p->read_cycle, (size_t)n * sizeof(uint64_t));
    memcpy(data, p->read_data, (size_t)n * 14);
    memmove(p->read_cycle, p->read_cycle + n, (size_t)(p->nreads - n) * sizeof(uint64_t));
    memmove(p->read_data, p->read_data + n, (size_t)(p->nreads - n) * 14);
    p->nreads -= n;
    return n;
}

int pil_stack_low(pil_t *p) {
    int a;
    for (a = p->paint_from; a <= p->paint_to; ++a)
        if (p->avr->data[a] != PAINT) return a;
    return -1;
}

int pil_ramend(pil_t *p) { return (int)p->avr->ramend; }

void pil_close(pil_t *p) {
    if (!p) return;
    avr_terminate(p->avr);
    free(p->uart);
    free(p);
}

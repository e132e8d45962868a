/* Emulator core: register bus, virtual time, interrupt dispatch and the super-loop. */
#include <string.h>

#include "app.h"
#include "emu.h"

uint8_t emu_reg[EMU_REGS];
uint64_t emu_now;
emu_counters_t emu_count;

static emu_read_fn read_hook[EMU_REGS];
static emu_write_fn write_hook[EMU_REGS];
static uint32_t events;
static uint32_t poll_cycles = 50; /* a pass of an idle super-loop: ~10 us */
static uint32_t isr_cycles = 30;  /* entry, context save, one flag, retfie */

/* Every bank mirror the firmware could use maps to one address here. */
static uint16_t canonical(uint16_t addr)
{
    return (uint16_t)(addr % EMU_REGS);
}

void emu_bus_hook(uint16_t addr, emu_read_fn rd, emu_write_fn wr)
{
    read_hook[addr] = rd;
    write_hook[addr] = wr;
}

uint8_t emu_sfr_read(uint16_t addr)
{
    addr = canonical(addr);
    return read_hook[addr] ? read_hook[addr](addr) : emu_reg[addr];
}

void emu_sfr_write(uint16_t addr, uint8_t value)
{
    addr = canonical(addr);
    if (write_hook[addr]) {
        write_hook[addr](addr, value);
    } else {
        emu_reg[addr] = value;
    }
}

void emu_raise(uint32_t ev)
{
    events |= ev;
}

/* PIR1: RCIF and TXIF mirror the USART; the other flags are plain bits. */
static uint8_t pir1_read(uint16_t addr)
{
    return (uint8_t)((emu_reg[addr] & ~0x30u) | usart_pir1_flags());
}

static void pir1_write(uint16_t addr, uint8_t value)
{
    emu_reg[addr] = (uint8_t)(value & ~0x30u);
}

static bool interrupt_pending(void)
{
    uint8_t intcon = REG(INTCON);
    uint8_t pir1 = pir1_read(SFR_ADDR_PIR1);

    if (!(intcon & SFR_BIT(INTCON, GIE))) {
        return false;
    }
    if ((intcon & SFR_BIT(INTCON, TMR0IE)) && (intcon & SFR_BIT(INTCON, TMR0IF))) {
        return true;
    }
    if (!(intcon & SFR_BIT(INTCON, PEIE))) {
        return false;
    }
    return (pir1 & REG(PIE1)) != 0u || (REG(PIR2) & REG(PIE2)) != 0u;
}

static void advance(uint32_t cycles)
{
    emu_now += cycles;
    timer0_advance();
    timer1_advance();
    timer2_advance();
    usart_advance();
}

int emu_abi_version(void)
{
    return EMU_ABI_VERSION;
}

void emu_reset(void)
{
    memset(emu_reg, 0, sizeof emu_reg);
    memset(read_hook, 0, sizeof read_hook);
    memset(write_hook, 0, sizeof write_hook);
    memset(&emu_count, 0, sizeof emu_count);
    emu_now = 0;
    events = 0;
    emu_bus_hook(SFR_ADDR_PIR1, pir1_read, pir1_write);
    REG(OPTION_REG) = 0xFF;
    ports_reset();
    usart_reset();
    timer0_reset();
    timer1_reset();
    timer2_reset();
    ccp_reset();
    eeprom_reset();
    encoder_reset();
    hbridge_reset();
    fw_init();
}

uint64_t emu_cycles(void)
{
    return emu_now;
}

void emu_set_costs(uint32_t poll, uint32_t isr)
{
    poll_cycles = poll ? poll : 1u;
    isr_cycles = isr ? isr : 1u;
}

uint32_t emu_run(uint32_t max_cycles)
{
    uint64_t start = emu_now;
    uint64_t end = start + max_cycles;

    while (emu_now < end && events == 0u) {
        if (interrupt_pending()) {
            /* The vector clears GIE; RETFIE sets it again. */
            REG(INTCON) &= (uint8_t)~SFR_BIT(INTCON, GIE);
            fw_isr();
            REG(INTCON) |= SFR_BIT(INTCON, GIE);
            emu_count.isr_calls++;
            advance(isr_cycles);
        }
        fw_poll();
        emu_count.poll_calls++;
        advance(poll_cycles);
    }
    return (uint32_t)(emu_now - start);
}

uint32_t emu_take_events(void)
{
    uint32_t ev = events;
    events = 0;
    return ev;
}

void emu_get_counters(emu_counters_t *out)
{
    *out = emu_count;
}
